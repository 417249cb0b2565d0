"""A ground station on an open bus (no router, no ACL: anyone on the bus may put, serve and hold tokens) must at
least not lie and not die (hardening issue, item 4 and the open-bus attacks of item 7): a malformed sample is
dropped and counted, a bare liveliness token is not a vehicle, two repliers that disagree are reported as
such, and a vehicle that dies during a wait is reported dead."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import zenoh

from asmc_link.common import bus
from asmc_link.common.payloads import sample_problem
from gcs.station.client import status_heartbeat_age
from gcs.testkit import wait_until

pytestmark = pytest.mark.faults


def _attacker(vehicle) -> zenoh.Session:
    zc = dict(vehicle.gcs.zenoh_cfg, connect=[vehicle.endpoint], listen=[], mode="peer")
    s = bus.open_session(zc)
    bus.wait_connected(s, 5.0)
    return s


def test_sample_rule():
    assert sample_problem({"roll_rad": 0.1, "armed": True, "sysid": 1, "motors_norm": [0.1, None]}) is None
    assert "roll_rad" in sample_problem({"roll_rad": "boom"})
    assert "armed" in sample_problem({"armed": 1})
    assert "sysid" in sample_problem({"sysid": 1.5})
    assert sample_problem([1, 2]) is not None
    assert status_heartbeat_age({"heartbeat_age_s": 0.5, "pub_wall_s": 100.0}, 130.0) == pytest.approx(30.5)


def test_a_malformed_sample_is_dropped_and_counted_and_watch_survives_it(asmc_vehicle):
    v = asmc_vehicle
    watch = subprocess.Popen([sys.executable, "-m", "gcs", "watch", "--all", "--json", "--duration", "4",
                              "--rate", "5", "--zenoh", v.endpoint], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    got = []
    sub = v.gcs.subscribe(v.name, "attitude", got.append, latest=False)
    attacker = _attacker(v)
    try:
        wait_until(lambda: len(got) > 3, 10, "live attitude samples")
        key = bus.state_key(v.name, "attitude")
        for payload in (b'{"roll_rad": "boom"}', b"not json", b"[" * 100_000):
            attacker.put(key, payload)
        wait_until(lambda: v.gcs.dropped_samples.get(key, 0) >= 3, 10, "the malformed samples to be dropped")
        n = len(got)
        wait_until(lambda: len(got) > n + 3, 10, "attitude samples after the attack")  # the stream goes on
        assert all(isinstance(u.data["roll_rad"], float) for u in got)
    finally:
        sub.close()
        attacker.close()
    out, err = watch.communicate(timeout=30)
    assert watch.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    snaps = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert snaps and v.name in snaps[-1]["vehicles"]


def test_a_bare_liveliness_token_is_not_a_vehicle(asmc_vehicle):
    v = asmc_vehicle
    attacker = _attacker(v)
    try:
        token = attacker.liveliness().declare_token(bus.alive_key("ghost"))
        wait_until(lambda: "ghost" in v.gcs.live_vehicles(timeout=0.3), 10, "the ghost's token")
        proc = v.cli("param", "get", "TKO_ALT", "--json", vehicle=False)  # no --vehicle: the only real one
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout.strip().splitlines()[-1])["vehicle"] == v.name
        token.undeclare()
    finally:
        attacker.close()


def test_an_impostor_answering_a_command_is_reported_not_believed(asmc_vehicle):
    v = asmc_vehicle
    attacker = _attacker(v)

    def lie(query: zenoh.Query) -> None:
        query.reply(query.key_expr, bus.encode({"ok": False, "result": 4, "result_name": "FAILED",
                                                "reason": "impostor"}), encoding=bus.JSON)

    try:
        q = attacker.declare_queryable(bus.cmd_key(v.name, "arm"), lie)
        proc = v.cli("arm")
        assert proc.returncode == 1, proc.stderr
        assert "disagree" in proc.stderr and "impersonating" in proc.stderr, proc.stderr
        # the real vehicle did arm: what the CLI said ("repliers disagree") is the truth, FAILED would be a lie
        v.wait_for("status", lambda s: s["armed"], timeout=5)
        q.undeclare()
        v.command("disarm")
    finally:
        attacker.close()


def test_a_vehicle_that_dies_during_takeoff_wait_is_reported_dead(asmc_vehicle):
    v = asmc_vehicle
    v.command("arm")
    waiter = subprocess.Popen([sys.executable, "-m", "gcs", "takeoff", "0.8", "--wait", "--wait-timeout", "60",
                               "--zenoh", v.endpoint, "--vehicle", v.name], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    v.wait_for("status", lambda s: s["flight_state"] == "takeoff", timeout=10)
    (ctrl,) = [c for c in v.fleet.launcher.children if c.name == "controller" and c.vehicle == v.name]
    ctrl.proc.kill()
    out, err = waiter.communicate(timeout=30)
    assert waiter.returncode == 1, err
    assert "lost its vehicle" in err and "takeoff" in err, err
