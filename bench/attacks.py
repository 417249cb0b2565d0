"""The loopback attacks of issue 13 against one live vehicle, as one command. Prints a JSON table.

Run: python bench/attacks.py              (about 1 minute: one real-time vehicle of gcs.testkit, its own ports)
     python bench/attacks.py --markdown   (the same as the README's table)

One vehicle (simulator, controller, bridge; real time, hover-short, waiting on the ground) on a private Zenoh bus,
and a raw pymavlink ground station on its GCS port (gcs.testkit.GcsTap). Each attack is sent, then what the
vehicle answered is compared with what it must answer; every row: attack -> expected, observed, pass. Last row:
after everything the vehicle still arms, takes off to 0.5 m and holds it (its altitude topic).
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from asmc_link.common import bus  # noqa: E402
from asmc_link.common.config import load_config  # noqa: E402
from asmc_link.common.mavio import mavlink as M  # noqa: E402
from asmc_link.common.mavio import new_mav, pack  # noqa: E402
from asmc_link.onboard.params import meta_by_name  # noqa: E402
from gcs.testkit import GcsTap, start_fleet  # noqa: E402

EXTREMES = (-1e9, 1e-30, 1e9, 3.4e38, math.nan, math.inf)


class Wire:
    """The tap's messages since a mark (PARAM_VALUE, STATUSTEXT, COMMAND_ACK), and a raw sender to the link."""

    def __init__(self, tap_port: int, sysid: int):
        self.msgs: list[Any] = []
        self.lock = threading.Lock()
        self.tap = GcsTap(tap_port, sysid, on_message=self._on)
        self.sysid = sysid
        self.mav = new_mav(255, M.MAV_COMP_ID_MISSIONPLANNER)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = self.tap.wait_addr()

    def _on(self, m: Any) -> None:
        self.msgs.append(m)  # (under the tap's lock)

    def mark(self) -> int:
        with self.tap.cv:
            return len(self.msgs)

    def send(self, frame: bytes) -> None:
        self.sock.sendto(frame, self.addr)

    def msg(self, m: Any, mavlink1: bool = False) -> None:
        if mavlink1:
            buf = m.pack(self.mav, force_mavlink1=True)
            self.mav.seq = (self.mav.seq + 1) % 256
        else:
            buf = pack(self.mav, m)
        self.send(buf)

    def wait(self, since: int, pred: Callable[[Any], bool], timeout: float = 3.0) -> Any:
        end = time.monotonic() + timeout
        with self.tap.cv:
            while True:
                for m in self.msgs[since:]:
                    if pred(m):
                        return m
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.tap.cv.wait(left)

    def texts(self, since: int) -> list[str]:
        with self.tap.cv:
            return [m.text for m in self.msgs[since:] if m.get_type() == "STATUSTEXT"]

    def param_value(self, name: str, since: int, timeout: float = 3.0) -> Any:
        return self.wait(since, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout)

    def read(self, name: str) -> float | None:
        i = self.mark()
        self.msg(self.mav.param_request_read_encode(self.sysid, 1, name.encode(), -1))
        m = self.param_value(name, i)
        return None if m is None else m.param_value

    def param_list(self, timeout: float = 10.0) -> dict[str, float]:
        """name -> value of every parameter the vehicle has (PARAM_REQUEST_LIST)."""
        i = self.mark()
        self.msg(self.mav.param_request_list_encode(self.sysid, 1))
        first = self.wait(i, lambda m: m.get_type() == "PARAM_VALUE", timeout)
        if first is None:
            return {}
        self.wait(i, lambda m: len({x.param_id for x in self.msgs[i:] if x.get_type() == "PARAM_VALUE"})
                  >= first.param_count, timeout)
        with self.tap.cv:
            return {m.param_id: m.param_value for m in self.msgs[i:] if m.get_type() == "PARAM_VALUE"}

    def frames_per_s(self, seconds: float = 2.0) -> float:
        n0 = self.tap.rx.frames  # frames, not datagrams: a tick's telemetry frames share one datagram
        time.sleep(seconds)
        return (self.tap.rx.frames - n0) / seconds

    def close(self) -> None:
        self.tap.close()
        self.sock.close()


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def attack_param_extremes(w: Wire, v: Any) -> tuple[str, str, bool]:
    meta = meta_by_name(load_config("hover-short"))
    values = w.param_list()
    names = [n for n in values if n in meta]
    refused = wrong = 0
    first_wrong = None
    for x in EXTREMES:
        for name in names:
            m = meta[name]
            out = not math.isfinite(x) or (m.min is not None and x < m.min) or (m.max is not None and x > m.max)
            if not out:
                continue
            old = values[name]
            i = w.mark()
            w.msg(w.mav.param_set_encode(w.sysid, 1, name.encode(), x, M.MAV_PARAM_TYPE_REAL32))
            echo = w.param_value(name, i)
            said = w.wait(i, lambda t, n=name: t.get_type() == "STATUSTEXT" and f"{n} unchanged" in t.text, 3.0)
            ok = echo is not None and _same(echo.param_value, old) and said is not None
            refused += ok
            wrong += not ok
            if not ok and first_wrong is None:
                first_wrong = f"; first: {name}={x:g} echo {None if echo is None else echo.param_value} old {old}"
    return (f"every value outside its range of {len(names)} parameters refused: old value + STATUSTEXT",
            f"{refused} refused with a reason, {wrong} not{first_wrong or ''}", wrong == 0 and refused > 0)


def attack_names(w: Wire, v: Any) -> tuple[str, str, bool]:
    before = w.read("TKO_ALT")
    seen = []
    for raw in (b"tko_alt", b"TKO_ALT\0junk"):
        i = w.mark()
        w.msg(w.mav.param_set_encode(w.sysid, 1, raw, 0.7, M.MAV_PARAM_TYPE_REAL32))
        w.wait(i, lambda m: m.get_type() == "STATUSTEXT", 2.0)
        seen.append(any("unknown parameter" in t.lower() for t in w.texts(i)))
    after = w.read("TKO_ALT")
    return ("tko_alt and TKO_ALT\\0junk: 'Unknown parameter', TKO_ALT unchanged",
            f"unknown said {seen}, TKO_ALT {before} -> {after}", all(seen) and after == before)


def attack_param_type(w: Wire, v: Any) -> tuple[str, str, bool]:
    before = w.read("TKO_ALT")
    i = w.mark()
    w.msg(w.mav.param_set_encode(w.sysid, 1, b"TKO_ALT", 0.7, M.MAV_PARAM_TYPE_INT32))
    echo = w.param_value("TKO_ALT", i)
    after = w.read("TKO_ALT")
    return ("PARAM_SET TKO_ALT with param_type INT32: refused (old value + reason)",
            f"echo {None if echo is None else echo.param_value}, TKO_ALT {before} -> {after}, texts "
            f"{w.texts(i)[:1]}", after == before and bool(w.texts(i)))


def attack_message_interval(w: Wire, v: Any) -> tuple[str, str, bool]:
    base = w.frames_per_s()
    mids = (0, 1, 24, 30, 31, 32, 33, 36, 62, 65, 74, 83, 85, 105, 141, 230, 245, 251)
    for mid in mids:
        w.msg(w.mav.command_long_encode(w.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1, 0, 0, 0, 0, 0))
    time.sleep(0.3)
    fast = w.frames_per_s()
    for mid in mids:  # back to the defaults
        w.msg(w.mav.command_long_encode(w.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0))
    return ("SET_MESSAGE_INTERVAL 1 us on every stream: the outgoing rate stays capped (budget 1200 frames/s "
            "of vehicle time)", f"{base:.0f} -> {fast:.0f} frames/s", fast < 1500)


def attack_unknown_gets_then_arm(w: Wire, v: Any) -> tuple[str, str, bool]:
    gs = v.gcs

    def get(k: int) -> None:
        try:
            gs.param_get(v.name, f"NOPE_{k}", timeout=2.0)
        except Exception:  # noqa: BLE001  (unknown parameter: the error is the point)
            pass

    ts = [threading.Thread(target=get, args=(k,)) for k in range(40)]
    for t in ts:
        t.start()
    t0 = time.monotonic()
    try:
        v.command("arm", timeout=5.0)
        armed, why = True, ""
    except Exception as e:  # noqa: BLE001
        armed, why = False, str(e)
    dt = time.monotonic() - t0
    for t in ts:
        t.join()
    try:
        v.command("disarm", timeout=5.0)
    except Exception:  # noqa: BLE001
        pass
    return ("40 Zenoh GETs of an unknown parameter, then arm: arm answered at once", f"armed={armed} in "
            f"{dt:.2f} s {why}", armed and dt < 3.0)


def attack_bus_put(w: Wire, v: Any) -> tuple[str, str, bool]:
    s = v.gcs._s
    q: queue.SimpleQueue = queue.SimpleQueue()
    with v.gcs.subscribe(v.name, "attitude", q, latest=False):
        q.get(timeout=3)  # subscribed
        s.put(bus.state_key(v.name, "attitude"), b'{"roll_rad":"boom"}')
        s.put(bus.state_key(v.name, "attitude"), b"\xff\xfe not json")
        t0 = time.time()
        att = q.get(timeout=3).data
        while att.get("pub_wall_s", 0) <= t0:
            att = q.get(timeout=3).data
    dropped = sum(v.gcs.dropped_samples.values())
    return ("malformed puts on state/attitude: dropped and counted, the next valid sample arrives",
            f"dropped {dropped}, roll {att['roll_rad']:.3f}", dropped >= 1 and isinstance(att["roll_rad"], float))


def attack_fake_token(w: Wire, v: Any) -> tuple[str, str, bool]:
    token = v.gcs._s.liveliness().declare_token(bus.alive_key("ghost"))
    try:
        time.sleep(0.3)
        rows = {r["name"]: r for r in v.gcs.vehicles(timeout=1.0)}
        ghost = rows.get("ghost", {})
        ok = v.name in rows and rows[v.name].get("connected") and not ghost.get("connected")
        return ("a fake liveliness token: the ghost is listed not connected, the real vehicle still connected",
                f"ghost {({k: ghost.get(k) for k in ('alive', 'connected')})}", bool(ok))
    finally:
        token.undeclare()


def _truncated(w: Wire) -> list[bytes]:
    f = pack(w.mav, w.mav.param_request_read_encode(w.sysid, 1, b"TKO_ALT", -1))
    return [f[:n] for n in (1, 5, 10, len(f) - 3, len(f) - 1)]


def attack_truncated(w: Wire, v: Any) -> tuple[str, str, bool]:
    n0 = w.tap.fresh_sys_status().errors_count3
    frames = _truncated(w)
    for f in frames:
        w.send(f)
    st = w.tap.wait(lambda t: t.sys_status if t.sys_status.errors_count3 >= n0 + len(frames) else None, 5.0,
                    "the truncated frames counted")
    return ("truncated MAVLink 2 frames: dropped and counted (SYS_STATUS errors_count3)",
            f"errors_count3 {n0} -> {st.errors_count3}", st.errors_count3 >= n0 + len(frames))


def attack_mavlink1(w: Wire, v: Any) -> tuple[str, str, bool]:
    i = w.mark()
    w.msg(w.mav.param_request_read_encode(w.sysid, 1, b"ASMC_Z_LAM", -1), mavlink1=True)
    m = w.param_value("ASMC_Z_LAM", i)
    return ("a MAVLink 1 PARAM_REQUEST_READ: answered", f"PARAM_VALUE {None if m is None else m.param_value}",
            m is not None)


def attack_nan_ignored(w: Wire, v: Any) -> tuple[str, str, bool]:
    i = w.mark()
    nan = math.nan
    w.msg(w.mav.command_long_encode(w.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                    nan, nan, nan, nan, nan, nan))
    ack = w.wait(i, lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE)
    ver = w.wait(i, lambda m: m.get_type() == "AUTOPILOT_VERSION")
    return ("NaN in the ignored params of REQUEST_MESSAGE: accepted and answered",
            f"ACK {None if ack is None else ack.result}, AUTOPILOT_VERSION {ver is not None}",
            ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and ver is not None)


def attack_list_flood(w: Wire, v: Any) -> tuple[str, str, bool]:
    i = w.mark()
    for _ in range(50):
        w.msg(w.mav.param_request_list_encode(w.sysid, 1))
    time.sleep(2.0)
    alive = v.wait_for("heartbeat", timeout=3) is not None
    got = w.read("ASMC_Z_LAM")
    n = sum(1 for m in w.msgs[i:] if m.get_type() == "PARAM_VALUE")
    return ("50 PARAM_REQUEST_LIST in a row: served at a bounded rate, other requests still answered",
            f"{n} PARAM_VALUE in 2 s, a read after it {'answered' if got is not None else 'lost'}",
            alive and got is not None)


def attack_big_payload(w: Wire, v: Any) -> tuple[str, str, bool]:
    payload = b"x" * (10 << 20)
    t0 = time.monotonic()
    replies = list(v.gcs._s.get(bus.cmd_key(v.name, "arm"), payload=payload, timeout=10.0))
    dt = time.monotonic() - t0
    errs = [r for r in replies if r.ok is None]
    st = v.wait_for("status", timeout=3)
    return ("a 10 MB Zenoh payload on cmd/arm: an error reply, nothing armed, the bridge alive",
            f"{len(errs)} error replies of {len(replies)} in {dt:.1f} s, {st.get('flight_state', '?')}",
            bool(errs) and len(errs) == len(replies) and not st.get("armed", False))


def attack_then_fly(w: Wire, v: Any) -> tuple[str, str, bool]:
    v.command("arm", timeout=5.0)
    v.command("takeoff", altitude_m=0.5, timeout=5.0)
    truth = v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.5) < 0.05, timeout=20)
    time.sleep(1.0)
    alt = v.latest("altitude")["altitude_m"]
    v.command("land", timeout=5.0)
    return ("after every attack: arm, take off to 0.5 m and hold it", f"altitude {alt:.3f} m (reached "
            f"{truth['altitude_m']:.3f})", abs(alt - 0.5) < 0.08)


ATTACKS = [attack_param_extremes, attack_names, attack_param_type, attack_message_interval,
           attack_unknown_gets_then_arm, attack_bus_put, attack_fake_token, attack_truncated, attack_mavlink1,
           attack_nan_ignored, attack_list_flood, attack_big_payload, attack_then_fly]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--markdown", action="store_true", help="print a markdown table instead of JSON")
    ap.add_argument("--only", help="comma-separated attack names (default: all)")
    args = ap.parse_args()
    rows = []
    t_start = time.monotonic()
    with start_fleet(1) as fleet:
        v = fleet[0]
        w = Wire(v.gcs_port, v.sysid)
        try:
            for attack in ATTACKS:
                name = attack.__name__.removeprefix("attack_")
                if args.only and name not in args.only.split(","):
                    continue
                t0 = time.monotonic()
                try:
                    expected, observed, ok = attack(w, v)
                except Exception as e:  # noqa: BLE001  (a failed attack is a row, not the end)
                    expected, observed, ok = "(see attack)", f"{type(e).__name__}: {str(e)[:200]}", False
                fleet.check_alive()
                rows.append({"attack": name, "expected": expected, "observed": observed, "pass": bool(ok),
                             "wall_s": round(time.monotonic() - t0, 2)})
        finally:
            w.close()
    out = {"rows": rows, "passed": sum(r["pass"] for r in rows), "total": len(rows),
           "wall_s": round(time.monotonic() - t_start, 1)}
    if args.markdown:
        print("| attack | expected | observed | pass |\n|---|---|---|---|")
        for r in rows:
            print(f"| {r['attack']} | {r['expected']} | {r['observed']} | {'yes' if r['pass'] else 'NO'} |")
    else:
        print(json.dumps(out, indent=1))
    return 0 if out["passed"] == out["total"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
