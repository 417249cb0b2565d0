"""One vehicle on the bus: VehicleBridge wires its MAVLink link (link.py), its state samples (state.py) and
its queryables (queries.py) to Zenoh, and is all that the process (process.py) talks to."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import zenoh

from asmc_link.bridge.link import Address, VehicleLink
from asmc_link.bridge.queries import VehicleQueries
from asmc_link.bridge.state import BusOutputs, VehicleState, answer_state
from asmc_link.common import bus


class VehicleBridge:
    """The bridge of one vehicle: its socket, receiver thread, Zenoh publishers, queryables and token."""

    def __init__(self, cfg: dict, instance: int, name: str | None, session: zenoh.Session, inbox: bus.Inbox):
        zc = cfg["zenoh"]
        links = cfg["links"]
        self.instance = instance
        self.name = name or (links["name"] if links["name"] else f"mambo{instance + 1}")
        self.request_rates = bool(zc["request_stream_rates"])
        self.rates = {t: float(zc["state_rates_hz"].get(t, 10.0)) for t in bus.STATE_TOPICS}
        self._jobs: queue.SimpleQueue | None = None
        self.t_start = time.monotonic()

        self.link = VehicleLink(cfg, instance, self.name, on_raw=self._on_raw, on_address=self._on_address,
                                on_frame=self._on_frame)
        self.outputs = BusOutputs(session, self.name)
        self.state = VehicleState(self.name, self.rates, float(zc["heartbeat_timeout_s"]), self.outputs.put,
                                  self.outputs.put_raw)
        self.queries = VehicleQueries(cfg, self.name, self.link, self.state, self.t_start)
        root = bus.vehicle_root(self.name)
        self.queryables = [
            session.declare_queryable(f"{root}/state/**", inbox.callback(("state", self))),
            session.declare_queryable(f"{root}/cmd/**", inbox.callback(("cmd", self))),
            session.declare_queryable(f"{root}/param/**", inbox.callback(("param", self))),
        ]
        self.token = session.liveliness().declare_token(bus.alive_key(self.name))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.link.run, args=(self.stop,), name=f"rx-{self.name}", daemon=True)

    @property
    def host(self) -> str:
        return self.link.host

    @property
    def port(self) -> int:
        return self.link.port

    # ---- the receiver thread's callbacks ---------------------------------------------------------------
    def _on_raw(self, m: Any, wall: float) -> None:
        self.state.raw(m, wall)

    def _on_address(self, addr: Address, first: bool) -> None:
        self.state.event("link", state="address", address=f"{addr[0]}:{addr[1]}", first=first)
        self.link.send_heartbeat()
        if self.request_rates and self._jobs is not None:
            self._jobs.put(("rates", self, None))

    def _on_frame(self, m: Any, wall: float) -> None:
        self.state.note_time(m)
        self.queries.waiters.offer(m)
        self.state.handle(m, wall)

    # ---- what the process calls ------------------------------------------------------------------------
    def send_heartbeat(self) -> None:
        self.link.send_heartbeat()

    def check_link(self) -> None:
        self.state.check_link()

    def status_sample(self) -> dict:
        mono = time.monotonic()
        link = self.link
        return self.state.status_sample(mono, (link.sysid, link.compid), link.status(mono), mono - self.t_start,
                                        self.queries.counters())

    def publish_status(self) -> None:
        self.state.publish_status(self.status_sample())

    def note_query(self) -> None:
        """Count a query to this vehicle (any kind)."""
        self.queries.queries += 1

    def answer_state(self, query: zenoh.Query) -> None:
        """A late joiner's GET on ``state/**``: the latest samples, ``status`` built fresh."""
        items = self.state.snapshot()
        items["status"] = {**self.status_sample(), "pub_wall_s": time.time()}
        answer_state(query, self.name, items)

    def run_job(self, kind: str, query: zenoh.Query | None) -> None:
        """A worker's job for this vehicle: ``rates`` (stream rate requests), ``cmd`` or ``param`` queries."""
        self.queries.run_job(kind, query, self.rates)

    def start(self, jobs: queue.SimpleQueue) -> None:
        self._jobs = jobs
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        entities: list[Any] = [self.token, *self.queryables, *self.outputs.entities()]
        for ent in entities:
            try:
                ent.undeclare()
            except Exception:
                pass
        self.link.close()

    def stats_line(self) -> str:
        """The ``stats k=v ...`` line printed at exit (gcs.session.processes.parse_stats reads it)."""
        q = self.queries
        d = {"vehicle": self.name, **self.link.rx.as_dict(), "seq_lost": self.link.seq_lost,
             "raw_frames": self.state.raw_frames, "commands": q.commands, "command_resends": q.command_resends,
             "queries": q.queries, **{f"pub_{k}": v for k, v in sorted(self.state.published.items())}}
        d.update(self.link.signing_stats())
        return "stats " + " ".join(f"{k}={v}" for k, v in d.items())
