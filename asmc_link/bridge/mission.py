"""The ``cmd/mission_upload``, ``cmd/mission_download`` and ``cmd/mission_clear`` queries: the mission protocol as a
ground station (MAVSDK's and QGroundControl's mission transfer are the model), with the bus carrying the items as
JSON objects in MISSION_ITEM_INT form (``asmc_link.common.mission_items.ITEM_KEYS``).

Upload: MISSION_COUNT, then each MISSION_REQUEST_INT / MISSION_REQUEST answered with its MISSION_ITEM_INT, until the
MISSION_ACK; when the vehicle says nothing for ``command_timeout_s`` the last frame is sent again, at most
``command_retries`` times in a row. Download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT per item
(resent the same way), MISSION_ACK ACCEPTED at the end. Clear: MISSION_CLEAR_ALL until its MISSION_ACK. The reply
names the vehicle's MAV_MISSION_RESULT and the STATUSTEXT reason it gave; a silent vehicle is the error
``timeout``. Items are checked here too (``items_from_args``), so a bad item never goes on the link."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from asmc_link.bridge.names import enum_name, f32
from asmc_link.bridge.requests import BadRequest
from asmc_link.common.mavio import mavlink
from asmc_link.common.mission_items import ITEM_KEYS, MissionItem, item_from_dict, item_to_dict

if TYPE_CHECKING:
    from asmc_link.bridge.queries import VehicleQueries

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
MAX_ITEMS = 1000


def short32(v: float) -> float:
    """A float32 as the shortest decimal that is the same float32 (0.6, not 0.6000000238418579)."""
    if v != v or v in (float("inf"), float("-inf")):
        return v
    for digits in range(6, 10):
        c = float(f"{v:.{digits}g}")
        if f32(c) == f32(v):
            return c
    return v


def mission_result_name(result: int) -> str:
    return enum_name("MAV_MISSION_RESULT", result, "MAV_MISSION_") or str(result)


def items_from_args(args: dict) -> list[MissionItem]:
    """The ``items`` of an upload query, each checked (BadRequest names the item and the field)."""
    unknown = sorted(set(args) - {"items"})
    if unknown:
        raise BadRequest("bad_request", f"unknown argument {unknown[0]!r}; expected items")
    items = args.get("items")
    if not isinstance(items, list) or len(items) > MAX_ITEMS:
        raise BadRequest("bad_request", f"items must be a list of at most {MAX_ITEMS} item objects "
                         f"({', '.join(ITEM_KEYS)})")
    out = []
    for i, d in enumerate(items):
        try:
            out.append(item_from_dict(d, i))
        except ValueError as e:
            raise BadRequest("bad_request", str(e)) from None
    return out


class MissionTransfer:
    """The mission transactions of one vehicle, over its queries' link, waiters and deadline."""

    def __init__(self, q: VehicleQueries) -> None:
        self.q = q

    def _mine(self, m: Any) -> bool:
        return getattr(m, "target_system", 0) in (0, self.q.link.tx_mav.srcSystem)

    def _item_pred(self, seq: int) -> Any:
        return lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq and self._mine(m)

    def _reply(self, ack: Any, mark: int, t0: float, **extra: Any) -> dict:
        q = self.q
        ok = ack.type == mavlink.MAV_MISSION_ACCEPTED
        if not ok:
            q._wait_for_reason(mark)
        return {"ok": ok, "result": int(ack.type), "result_name": mission_result_name(ack.type),
                "reason": q.state.texts.reason_since(mark), "elapsed_s": round(time.monotonic() - t0, 3), **extra}

    def upload(self, args: dict) -> dict:
        q = self.q
        q._require_link()
        items = items_from_args(args)
        link, texts = q.link, q.state.texts
        ts, tc = link.target
        t0, mark = time.monotonic(), texts.seq
        w = q.waiters.expect(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                             and getattr(m, "mission_type", MISSION) == MISSION and self._mine(m))
        try:
            q.commands += 1
            last = link.tx_mav.mission_count_encode(ts, tc, len(items), MISSION)
            q._before_send("mission upload", True)
            link.send(last)
            quiet = 0
            resends = 0
            while True:
                m = w.get(q._wait_s(q.cmd_timeout))
                if m is None:
                    if quiet >= q.cmd_retries or not q._before_send("mission upload", False):
                        raise BadRequest("timeout", f"mission upload to {q.name}: no answer after {quiet + 1} "
                                         f"sends in {time.monotonic() - t0:.1f} s", reason=texts.reason_since(mark))
                    quiet += 1
                    resends += 1
                    q.command_resends += 1
                    link.send(last)
                    continue
                quiet = 0
                if m.get_type() == "MISSION_ACK":
                    return self._reply(m, mark, t0, count=len(items), resends=resends)
                seq = int(m.seq)
                if not 0 <= seq < len(items):
                    continue  # (the vehicle answers a wrong sequence with its ACK)
                it = items[seq]
                last = link.tx_mav.mission_item_int_encode(ts, tc, seq, it.frame, it.command, int(seq == 0),
                                                           it.autocontinue, it.param1, it.param2, it.param3,
                                                           it.param4, it.x, it.y, it.z, MISSION)
                link.send(last)
        finally:
            q.waiters.unexpect(w)

    def _ask(self, w: Any, msg: Any, what: str, t0: float) -> Any:
        """Send msg until w gets an answer (retries); BadRequest timeout otherwise."""
        q = self.q
        for attempt in range(q.cmd_retries + 1):
            if not q._before_send(what, attempt == 0):
                break
            if attempt:
                q.command_resends += 1
            q.link.send(msg)
            m = w.get(q._wait_s(q.cmd_timeout))
            if m is not None:
                return m
        raise BadRequest("timeout", f"{what} from {q.name}: no answer after {q.cmd_retries + 1} sends in "
                         f"{time.monotonic() - t0:.1f} s")

    def download(self, args: dict) -> dict:
        q = self.q
        q._require_link()
        if args:
            raise BadRequest("bad_request", f"mission_download takes no arguments, got {sorted(args)[0]!r}")
        link = q.link
        ts, tc = link.target
        t0 = time.monotonic()
        q.commands += 1
        w = q.waiters.expect(lambda m: m.get_type() == "MISSION_COUNT"
                             and getattr(m, "mission_type", MISSION) == MISSION and self._mine(m))
        try:
            count = int(self._ask(w, link.tx_mav.mission_request_list_encode(ts, tc, MISSION),
                                  "mission count", t0).count)
        finally:
            q.waiters.unexpect(w)
        items = []
        for seq in range(count):
            w = q.waiters.expect(self._item_pred(seq))
            try:
                m = self._ask(w, link.tx_mav.mission_request_int_encode(ts, tc, seq, MISSION),
                              f"mission item {seq}", t0)
            finally:
                q.waiters.unexpect(w)
            items.append(item_to_dict(MissionItem(seq, int(m.frame), int(m.command), int(m.autocontinue),
                                                  short32(m.param1), short32(m.param2), short32(m.param3),
                                                  short32(m.param4), int(m.x), int(m.y), short32(m.z))))
        link.send(link.tx_mav.mission_ack_encode(ts, tc, mavlink.MAV_MISSION_ACCEPTED, MISSION))
        return {"ok": True, "result": 0, "result_name": "ACCEPTED", "count": count, "items": items,
                "home": self._home(t0), "elapsed_s": round(time.monotonic() - t0, 3)}

    def _home(self, t0: float) -> list[float]:
        """The vehicle's HOME_POSITION as [latitude deg, longitude deg, AMSL m] (a .plan's plannedHomePosition):
        the one the bridge heard last (streamed at 0.5 Hz), else asked for (MAV_CMD_REQUEST_MESSAGE)."""
        q = self.q
        h = q.state.home
        if h is not None:
            return [h["lat_deg"], h["lon_deg"], h["alt_amsl_m"]]
        link = q.link
        ts, tc = link.target
        w = q.waiters.expect(lambda m: m.get_type() == "HOME_POSITION")
        try:
            m = self._ask(w, link.tx_mav.command_long_encode(ts, tc, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                             mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0),
                          "home position", t0)
        finally:
            q.waiters.unexpect(w)
        return [m.latitude * 1e-7, m.longitude * 1e-7, m.altitude / 1000.0]

    def clear(self, args: dict) -> dict:
        q = self.q
        q._require_link()
        if args:
            raise BadRequest("bad_request", f"mission_clear takes no arguments, got {sorted(args)[0]!r}")
        link, texts = q.link, q.state.texts
        ts, tc = link.target
        t0, mark = time.monotonic(), texts.seq
        q.commands += 1
        w = q.waiters.expect(lambda m: m.get_type() == "MISSION_ACK" and self._mine(m))
        try:
            ack = self._ask(w, link.tx_mav.mission_clear_all_encode(ts, tc, MISSION), "mission clear", t0)
        finally:
            q.waiters.unexpect(w)
        return self._reply(ack, mark, t0)
