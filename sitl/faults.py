"""Fault injection on the HIL link (config section ``faults.hil``), applied inside the simulator.

One ``HilFaults`` per direction (sensor datagrams out, actuator answers in) decides, per datagram and from its
own seeded random stream, whether the datagram is dropped, delivered twice, held back and delivered after the
next one (reordering), and when it is due: now + ``delay_ms`` + uniform [0, ``jitter_ms``] of wall time.
Datagrams that are not due yet wait in a small time-ordered queue; the simulator's link polls every step and
takes whatever is due (``due``), so no thread is needed.

Why in the simulator and not a relay: one process owns the whole fault stream, it is configured like
everything else, and the world's own random streams (sensor noise, ``run.seed``) are untouched by it, so a
lockstep flight with faults must equal the same flight without them (the link recovers by resending).

Every decision draws the same four uniforms, whatever the configuration: with the same ``faults.seed`` the
datagrams lost at 5 % loss are a subset of those lost at 20 %.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class HilFaultConfig:
    """``faults.hil``: probabilities per datagram, extra latency in wall milliseconds."""

    loss: float = 0.0  # probability that a datagram is dropped
    duplicate: float = 0.0  # probability that it is delivered twice
    reorder: float = 0.0  # probability that it is held back and delivered after the next one
    delay_ms: float = 0.0  # fixed extra latency
    jitter_ms: float = 0.0  # plus uniform [0, jitter_ms]

    @classmethod
    def from_dict(cls, d: dict) -> HilFaultConfig:
        return cls(**{f.name: float(d[f.name]) for f in fields(cls) if f.name in d})

    @property
    def active(self) -> bool:
        """False when every fault is off: the link then takes its plain path, at no cost."""
        return any(getattr(self, f.name) > 0 for f in fields(self))


@dataclass
class HilFaultStats:
    """What one direction injected (SimLink prints these with a direction suffix)."""

    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0  # held back behind the next datagram
    delayed: int = 0  # queued for later delivery (delay or jitter > 0)


class HilFaults:
    """The fault decisions of one direction of the link; pure apart from its random stream and its queue."""

    def __init__(self, cfg: HilFaultConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.stats = HilFaultStats()
        self._delay_s = cfg.delay_ms * 1e-3
        self._jitter_s = cfg.jitter_ms * 1e-3
        self._held: bytes | None = None  # the datagram held back for reordering
        self._queue: list[tuple[float, int, bytes]] = []  # (due wall time, sequence, datagram)
        self._seq = 0

    def offer(self, data: bytes, now_s: float) -> list[bytes]:
        """A datagram enters the link at wall time now_s: the datagrams deliverable now (possibly none,
        possibly this one twice, possibly a held-back one after it). Later ones go to the queue."""
        cfg, st = self.cfg, self.stats
        u_loss, u_dup, u_reorder, u_jitter = self.rng.random(4)
        if u_loss < cfg.loss:
            st.dropped += 1
            return []
        copies = [data]
        if u_dup < cfg.duplicate:
            st.duplicated += 1
            copies.append(data)
        if self._held is None and u_reorder < cfg.reorder:
            st.reordered += 1
            self._held = data  # of a duplicated one, one copy goes now and the other after the next
            copies = copies[1:]
        elif self._held is not None:
            copies.append(self._held)  # overtaken by this one
            self._held = None
        lag_s = self._delay_s + self._jitter_s * u_jitter
        if lag_s <= 0.0 or not copies:
            return copies
        due_s = now_s + lag_s
        for c in copies:
            st.delayed += 1
            heapq.heappush(self._queue, (due_s, self._seq, c))
            self._seq += 1
        return []

    def due(self, now_s: float) -> list[bytes]:
        """Queued datagrams whose time has come, in delivery order."""
        q = self._queue
        out = []
        while q and q[0][0] <= now_s:
            out.append(heapq.heappop(q)[2])
        return out

    def next_due_s(self) -> float | None:
        """Wall time of the next queued delivery (None: nothing queued)."""
        return self._queue[0][0] if self._queue else None


def hil_faults_from_config(cfg: dict) -> tuple[HilFaults, HilFaults] | None:
    """(outgoing, incoming) fault injectors from the ``faults`` section, or None when all are off. The two
    directions draw from two children of SeedSequence(faults.seed), so one direction's traffic does not shift
    the other's decisions."""
    fc = HilFaultConfig.from_dict(cfg["faults"]["hil"])
    if not fc.active:
        return None
    out_seq, in_seq = np.random.SeedSequence(int(cfg["faults"]["seed"])).spawn(2)
    return HilFaults(fc, np.random.default_rng(out_seq)), HilFaults(fc, np.random.default_rng(in_seq))
