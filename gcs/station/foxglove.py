"""`asmc-gcs foxglove`: the live fleet in Foxglove, a WebSocket server (foxglove-sdk) fed from the Zenoh bus.

Open Foxglove, "Open connection", ``ws://127.0.0.1:8765`` (the Foxglove WebSocket protocol,
``foxglove.websocket.v1``). Per vehicle ``<v>``, from every live vehicle's state on the bus (GroundStation):

- ``/<v>/<topic>`` JSON for each state topic (attitude, altitude, position, motors, control, estimate, status,
  heartbeat) and ``/<v>/sim/truth``, the samples as the bridge publishes them (a JSON schema from the first);
- ``/tf``: foxglove.FrameTransform ``world`` -> ``ned`` (rotated so that z is up) and ``ned`` -> ``<v>`` from the
  vehicle's attitude and local position, so the 3D panel shows the fleet;
- ``/<v>/events``: foxglove.Log of the vehicle's status texts (``/<v>/event`` JSON keeps every event).

Channels appear as vehicles do (a late vehicle is advertised when its first sample arrives). The messages are
logged with the reception wall time; the sample keeps the vehicle's ``time_boot_ms``.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from asmc_link.common.geometry import quat_from_euler

_SQRT_HALF = math.sqrt(0.5)
_JSON_TYPES = {bool: "boolean", int: "number", float: "number", str: "string", dict: "object", list: "array"}


def json_schema(title: str, sample: dict) -> dict:
    """A JSON schema naming the first sample's fields and their types (Foxglove's Plot panel lists them)."""
    props = {k: {"type": _JSON_TYPES.get(type(v), "null")} for k, v in sample.items() if v is not None}
    return {"title": title, "type": "object", "properties": props}


class FoxgloveLive:
    """Everything every live vehicle publishes, onto a Foxglove WebSocket server until ``close``."""

    def __init__(self, gs, host: str = "127.0.0.1", port: int = 8765, name: str = "asmc-link"):
        self.gs = gs
        self.host = host
        self.port = port
        self.name = name
        self.server: Any = None
        self._ctx: Any = None
        self._channels: dict[str, Any] = {}
        self._tf: Any = None
        self._logs: dict[str, Any] = {}
        self._pos: dict[str, dict] = {}
        self._lock = threading.Lock()
        self._subs: list = []
        self.messages = 0
        self.t0 = time.monotonic()

    def start(self) -> FoxgloveLive:
        """Start the server (``OSError``-like errors from foxglove-sdk when the port is taken) and subscribe."""
        import foxglove
        from foxglove.channels import FrameTransformChannel

        self._ctx = foxglove.Context()
        self.server = foxglove.start_server(name=self.name, host=self.host, port=self.port, context=self._ctx)
        self.port = self.server.port  # port 0: the one the system chose
        self._tf = FrameTransformChannel("/tf", context=self._ctx)
        self._static_tf()
        self._subs.append(self.gs.subscribe("*", "*", self._on_state, latest=True))
        self._subs.append(self.gs.subscribe("*", "sim/truth", self._on_state, latest=False))
        self._subs.append(self.gs.events("*", self._on_event))
        return self

    def _static_tf(self) -> None:
        from foxglove.messages import FrameTransform, Quaternion, Vector3

        self._tf.log(FrameTransform(parent_frame_id="world", child_frame_id="ned",
                                    translation=Vector3(x=0.0, y=0.0, z=0.0),
                                    rotation=Quaternion(x=_SQRT_HALF, y=_SQRT_HALF, z=0.0, w=0.0)))

    def _channel(self, topic: str, sample: dict) -> Any:
        import foxglove

        ch = self._channels.get(topic)
        if ch is None:
            title = "asmc." + "".join(p.capitalize() for p in topic.strip("/").replace("/", "_").split("_"))
            ch = self._channels[topic] = foxglove.Channel(topic, schema=json_schema(title, sample),
                                                          context=self._ctx)
        return ch

    def _on_state(self, u) -> None:
        if not isinstance(u.data, dict):
            return
        with self._lock:
            self._channel(f"/{u.vehicle}/{u.topic}", u.data).log(u.data)
            self.messages += 1
            if u.topic == "position":
                self._pos[u.vehicle] = u.data
            elif u.topic == "attitude":
                self._vehicle_tf(u.vehicle, u.data)

    def _vehicle_tf(self, vehicle: str, att: dict) -> None:
        from foxglove.messages import FrameTransform, Quaternion, Vector3

        try:
            qw, qx, qy, qz = quat_from_euler(float(att["roll_rad"]), float(att["pitch_rad"]), float(att["yaw_rad"]))
        except (KeyError, TypeError, ValueError):
            return
        pos = self._pos.get(vehicle) or {}
        self._tf.log(FrameTransform(parent_frame_id="ned", child_frame_id=vehicle,
                                    translation=Vector3(x=float(pos.get("north_m") or 0.0),
                                                        y=float(pos.get("east_m") or 0.0),
                                                        z=float(pos.get("down_m") or 0.0)),
                                    rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
        self.messages += 1

    def _on_event(self, u) -> None:
        from foxglove.channels import LogChannel
        from foxglove.messages import Log, LogLevel

        e = u.data if isinstance(u.data, dict) else {}
        with self._lock:
            self._channel(f"/{u.vehicle}/event", e).log(e)
            self.messages += 1
            if e.get("kind") == "statustext":
                ch = self._logs.get(u.vehicle)
                if ch is None:
                    ch = self._logs[u.vehicle] = LogChannel(f"/{u.vehicle}/events", context=self._ctx)
                sev = int(e.get("severity", 6))
                level = LogLevel.Error if sev <= 3 else LogLevel.Warning if sev == 4 else LogLevel.Info
                ch.log(Log(level=level, message=str(e.get("text", "")), name=u.vehicle, file="", line=0))
                self.messages += 1

    def stats(self) -> dict:
        """Messages logged, topics, and the rate since start."""
        dt = max(1e-9, time.monotonic() - self.t0)
        return {"port": self.port, "topics": sorted(self._channels), "messages": self.messages,
                "rate_hz": round(self.messages / dt, 1), "elapsed_s": round(dt, 3)}

    def close(self) -> dict:
        for s in self._subs:
            s.close()
        if self.server is not None:
            self.server.stop()
            self.server = None
        return self.stats()


def serve(gs, host: str, port: int, duration: float | None = None, announce=None) -> dict:
    """Serve until ``duration`` seconds passed or Ctrl-C / SIGTERM; the stats."""
    import signal

    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: stop.set())
    live = FoxgloveLive(gs, host, port).start()
    if announce is not None:
        announce(live)
    try:
        stop.wait(duration)
    finally:
        stats = live.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    return stats
