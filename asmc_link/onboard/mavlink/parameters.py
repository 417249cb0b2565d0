"""The MAVLink parameter protocol (ArduPilot's GCS_Param) over the vehicle's `params.ParamTable`: PARAM_REQUEST_LIST
streams every PARAM_VALUE, paced (PARAM_BURST per read, at least PARAM_GAP_S apart: QGC wants no gap over 3 s),
PARAM_REQUEST_READ answers one (by index, else by name), PARAM_SET validates, sets and echoes the value in force;
an unknown name or a refused value gets a WARNING STATUSTEXT."""

from __future__ import annotations

from collections import deque
from typing import Any

from asmc_link.onboard.mavlink.port import M, Port
from asmc_link.onboard.params import ParamTable

PARAM_BURST = 4
PARAM_GAP_S = 0.002


class ParamProtocol:
    """PARAM_* requests of ground stations, answered on `port`."""

    def __init__(self, port: Port, table: ParamTable) -> None:
        self.port = port
        self.table = table
        self._queue: deque[int] = deque()
        self._last_burst_s = 0.0

    @property
    def streaming(self) -> bool:
        """A PARAM_REQUEST_LIST is still being answered."""
        return bool(self._queue)

    def _value(self, index: int) -> bytes:
        t = self.table
        return self.port.pack(self.port.mav.param_value_encode(t.name_at(index).encode(), t.value_at(index),
                                                               M.MAV_PARAM_TYPE_REAL32, len(t), index))

    def on_request_list(self, m: Any) -> None:
        self._queue = deque(range(len(self.table)))
        self.stream()

    def stream(self) -> None:
        """The next burst of the list, if PARAM_GAP_S passed since the last one."""
        now = self.port.clock()
        if now - self._last_burst_s < PARAM_GAP_S:
            return
        self._last_burst_s = now
        q = self._queue
        for _ in range(PARAM_BURST):
            if not q:
                break
            self.port.send(self._value(q.popleft()))

    def _lookup(self, param_id: Any, index: int) -> int | None:
        if index is not None and index >= 0:
            return index if index < len(self.table) else None
        name = param_id.decode("ascii", "replace") if isinstance(param_id, bytes) else str(param_id)
        return self.table.index_of(name.rstrip("\x00"))

    def on_request_read(self, m: Any) -> None:
        i = self._lookup(m.param_id, m.param_index)
        if i is None:
            what = m.param_id if m.param_index < 0 else f"#{m.param_index}"
            self.port.statustext(f"Unknown parameter {what}", M.MAV_SEVERITY_WARNING)
            return
        self.port.send(self._value(i))

    def on_set(self, m: Any) -> None:
        i = self._lookup(m.param_id, -1)
        if i is None:
            self.port.statustext(f"Unknown parameter {m.param_id}", M.MAV_SEVERITY_WARNING)
            return
        reason = self.table.set_at(i, m.param_value)
        self.port.send(self._value(i))
        if reason is not None:
            self.port.statustext(f"{self.table.name_at(i)} unchanged: {reason}", M.MAV_SEVERITY_WARNING)
