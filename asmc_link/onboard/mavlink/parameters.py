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
_ID_OFFSET = {M.MAVLINK_MSG_ID_PARAM_SET: 6, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: 4}  # param_id in the payload


def raw_param_id(m: Any) -> bytes:
    """The 16 bytes of param_id as they came on the wire. pymavlink cuts the name at its first NUL, so
    ``TKO_ALT\\0junk`` would pass as TKO_ALT: MAVLink names are exact, and bytes after the NUL make another name."""
    msgbuf = m.get_msgbuf()
    if not msgbuf:  # built here, never packed: nothing came on a wire
        return b""
    buf = bytes(msgbuf)
    header = 10 if buf[0] == 0xFD else 6  # MAVLink 2 / 1
    payload = buf[header:header + buf[1]].ljust(32, b"\x00")  # MAVLink 2 trims trailing zeros
    off = _ID_OFFSET[m.get_msgId()]
    return payload[off:off + 16]


def _exact_name(m: Any) -> str | None:
    """The parameter name, or None when bytes follow its terminating NUL (not a name of ours)."""
    raw = raw_param_id(m)
    name, _, rest = raw.partition(b"\x00")
    if rest.strip(b"\x00"):
        return None
    return name.decode("ascii", "replace")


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
        if m.param_index < 0 and _exact_name(m) is None:
            i = None
        if i is None:
            what = m.param_id if m.param_index < 0 else f"#{m.param_index}"
            self.port.statustext(f"Unknown parameter {what}", M.MAV_SEVERITY_WARNING)
            return
        self.port.send(self._value(i))

    def on_set(self, m: Any) -> None:
        i = self._lookup(m.param_id, -1) if _exact_name(m) is not None else None
        if i is None:
            self.port.statustext(f"Unknown parameter {m.param_id}", M.MAV_SEVERITY_WARNING)
            return
        reason = self.table.set_at(i, m.param_value, param_type=m.param_type)
        self.port.send(self._value(i))
        if reason is not None:
            self.port.statustext(f"{self.table.name_at(i)} unchanged: {reason}", M.MAV_SEVERITY_WARNING)
