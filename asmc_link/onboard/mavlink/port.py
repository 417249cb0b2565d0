"""What every protocol module of the GCS link gets injected: the MAVLink encoder, a way to send bytes to every
ground station, the packer (sequence number, signing) and STATUSTEXT out, and the wall clock. Protocol modules
never touch a socket, so a test drives them with a list for `send` and a fake clock."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from asmc_link.common.mavio import mavlink

M = mavlink
GCS_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1


@dataclass(frozen=True)
class Port:
    """mav: pymavlink MAVLink (its *_encode build messages); pack: message -> bytes (advances the sequence,
    signs); send: bytes -> every ground station; statustext(text, severity); clock: wall seconds (monotonic);
    clock_ns: the same in integer nanoseconds (TIMESYNC)."""

    mav: Any
    pack: Callable[[Any], bytes]
    send: Callable[[bytes], None]
    statustext: Callable[[str, int], None]
    clock: Callable[[], float]
    clock_ns: Callable[[], int] = time.monotonic_ns

    def reply(self, msg: Any) -> None:
        """Pack and send one message."""
        self.send(self.pack(msg))
