"""Bridge queries carry a deadline and one slow kind cannot starve another (issue 13), through the real
processes of the test kit (simulator, controller, bridge, a ground station on a private Zenoh bus)."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from asmc_link.common import bus
from gcs.station.client import UnknownParameter


def _fire(gs, key: str, payload=None, timeout: float = 30.0):
    """A GET that is not waited for (its replies collect in the returned handler)."""
    kw = {"timeout": timeout}
    if payload is not None:
        kw["payload"] = json.dumps(payload)
    return gs._s.get(key, **kw)


def _errors(handler) -> list[dict]:
    out = []
    for r in handler:
        if r.ok is None:
            out.append(bus.decode(r.err.payload))
        else:
            out.append({"ok": bus.decode(r.ok.payload)})
    return out


def test_a_flood_of_unknown_parameter_reads_does_not_delay_an_arm(asmc_vehicle):
    v = asmc_vehicle
    gs = v.gcs
    v.wait_for("attitude", timeout=10)
    t0 = time.monotonic()
    v.command("disarm")  # the normal time of a command, for reference
    normal = time.monotonic() - t0
    flood = [_fire(gs, bus.param_key(v.name, "NOPE")) for _ in range(40)]  # the 40 GETs in ~20 ms
    time.sleep(0.05)
    t0 = time.monotonic()
    reply = v.command("arm")
    arm_s = time.monotonic() - t0
    assert reply["ok"] and arm_s < max(1.0, 5 * normal), (arm_s, normal)  # before: ~10 s, then "Timeout"
    v.command("disarm")
    kinds = [e.get("error") for h in flood for e in _errors(h)]
    assert kinds == ["unknown_parameter"] * 40, kinds  # each ended by the vehicle's "Unknown parameter"
    with pytest.raises(UnknownParameter, match="no parameter 'NOPE'"):
        gs.param_get(v.name, "NOPE")
    p = v.cli("param", "get", "NOPE")
    assert p.returncode == 1 and "no parameter" in p.stderr, (p.returncode, p.stderr)  # before: exit 3


def test_a_command_that_expired_in_the_queue_never_acts(asmc_vehicle):
    v = asmc_vehicle
    gs = v.gcs
    v.wait_for("attitude", timeout=10)
    (ctl,) = [c for c in v.fleet.launcher.children if c.name == "controller" and c.vehicle == v.name]
    os.kill(ctl.proc.pid, signal.SIGSTOP)  # the vehicle answers nothing: every command takes its full retries
    try:
        busy = [_fire(gs, bus.cmd_key(v.name, "land")) for _ in range(2)]  # both command workers, ~2 s each
        time.sleep(0.05)
        arm = _fire(gs, bus.cmd_key(v.name, "arm"), {"timeout_s": 1.0}, timeout=5.0)
        (r,) = _errors(arm)
    finally:
        os.kill(ctl.proc.pid, signal.SIGCONT)
    assert r.get("error") == "expired", r
    for h in busy:
        list(h)
    time.sleep(2.0)  # what the controller had in its socket buffer is served now: two lands, no arm
    st = v.status()
    assert not st["armed"], st
    assert gs.latest(v.name, "status")["bridge"]["expired"] >= 1
