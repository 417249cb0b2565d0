"""The ground station and a vehicle on two hosts, each behind its own Zenoh router (docs/architecture.md, section 5).

Two network namespaces made by the test stand for the two machines: ``asmc-veh-<r>`` (simulator, controller,
bridge in real time, the bridge a Zenoh client of the vehicle's router) and ``asmc-gcs-<r>`` (the GCS router
and the ``python -m gcs`` CLI), joined by a veth pair with a random private /30 out of 10.213.0.0/16. The
routers listen on their own address and connect to each other; nothing else is routed, so no packet leaves
the test's namespaces. Needs root (``ip netns``); skipped with the reason otherwise. Every process and both
namespaces go away in the fixture's teardown, pass or fail.
"""

from __future__ import annotations

import json
import os
import random
import secrets
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from asmc_link.common import config as cfgmod
from asmc_link.common.config import load_config
from gcs.session.sim import vehicle_configs

ROUTER_PORT = 7447
STEP_TIMEOUT_S = 15.0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=check)


def _last_json(proc: subprocess.CompletedProcess) -> dict:
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    assert lines, f"no JSON on stdout (rc {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(lines[-1])


class TwoHosts:
    """Two namespaces on a veth pair and the processes the test starts in them."""

    def __init__(self, workdir: Path):
        self.r = secrets.token_hex(3)
        self.veh_ns, self.gcs_ns = f"asmc-veh-{self.r}", f"asmc-gcs-{self.r}"
        base = random.randrange(0, 64) * 4  # a /30 inside 10.213.x.0/24
        x = random.randrange(0, 256)
        self.veh_addr, self.gcs_addr = f"10.213.{x}.{base + 1}", f"10.213.{x}.{base + 2}"
        self.workdir = workdir
        self.procs: list[tuple[str, subprocess.Popen, Path]] = []
        self.made: list[str] = []

    # ---- the network -----------------------------------------------------------------------------------
    def up(self) -> None:
        for ns in (self.veh_ns, self.gcs_ns):
            _ip("netns", "add", ns)
            self.made.append(ns)
        a, b = f"av{self.r}", f"ag{self.r}"  # interface names <= 15 characters
        _ip("link", "add", a, "type", "veth", "peer", "name", b)
        try:
            _ip("link", "set", a, "netns", self.veh_ns)
            _ip("link", "set", b, "netns", self.gcs_ns)
        except subprocess.CalledProcessError:
            _ip("link", "del", a, check=False)
            raise
        for ns, dev, addr in ((self.veh_ns, a, self.veh_addr), (self.gcs_ns, b, self.gcs_addr)):
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")

    def down(self) -> None:
        for _name, p, _log in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 5.0
        for _name, p, _log in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for ns in self.made:  # anything left in our own namespaces was started by this test
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", ns, check=False)  # removes its end of the veth pair, and so the pair

    # ---- processes -------------------------------------------------------------------------------------
    def spawn(self, ns: str, name: str, module: str, *args: str) -> subprocess.Popen:
        log = self.workdir / f"{name}.log"
        with open(log, "w") as errf:
            p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", module, *args],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errf,
                                 cwd=self.workdir)
        self.procs.append((name, p, log))
        return p

    def check_alive(self) -> None:
        for name, p, log in self.procs:
            if p.poll() is not None:
                pytest.fail(f"{name} exited with {p.returncode}:\n{log.read_text(errors='replace')[-2000:]}",
                            pytrace=False)

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{log.read_text(errors='replace')[-1200:]}" for n, _p, log in self.procs)

    def router(self, ns: str, listen: str, connect: str) -> None:
        name = f"router-{ns}"
        self.spawn(ns, name, "gcs", "router", "--listen", f"tcp/{listen}:{ROUTER_PORT}",
                   "--connect", f"tcp/{connect}:{ROUTER_PORT}")
        log = self.workdir / f"{name}.log"
        self.wait(lambda: "listening on" in log.read_text(errors="replace"), 10.0, f"{name} to listen")

    def gcs_cli(self, *args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
        cmd = ["ip", "netns", "exec", self.gcs_ns, sys.executable, "-m", "gcs", *args,
               "--zenoh", f"tcp/{self.gcs_addr}:{ROUTER_PORT}"]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=self.workdir)

    def wait(self, pred, timeout: float, what: str, every: float = 0.1):
        end = time.monotonic() + timeout
        while True:
            self.check_alive()
            got = pred()
            if got:
                return got
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n{self.logs()}")
            time.sleep(every)


@pytest.fixture
def two_hosts(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("needs root: network namespaces (ip netns add) for the two hosts")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 (`ip`) for the network namespaces")
    probe = f"asmc-probe-{secrets.token_hex(3)}"
    got = _ip("netns", "add", probe, check=False)
    if got.returncode != 0:
        pytest.skip(f"`ip netns add` fails here: {got.stderr.strip() or got.returncode}")
    _ip("netns", "del", probe, check=False)
    hosts = TwoHosts(tmp_path)
    try:
        try:
            hosts.up()
        except subprocess.CalledProcessError as e:
            pytest.skip(f"cannot build the veth pair between namespaces: {' '.join(e.cmd)}: {e.stderr.strip()}")
        yield hosts
    finally:
        hosts.down()


def test_gcs_flies_a_vehicle_on_another_host_through_two_routers(two_hosts):
    h = two_hosts
    t0 = time.monotonic()
    # each host its own router, connected to the other's
    h.router(h.veh_ns, h.veh_addr, h.gcs_addr)
    h.router(h.gcs_ns, h.gcs_addr, h.veh_addr)

    # the vehicle host: simulator, controller, bridge in real time; the bridge a client of the local router
    cfg = load_config(scenario="hover-short")
    (vc,) = vehicle_configs(cfg, 1, f"tcp/{h.veh_addr}:{ROUTER_PORT}")
    vc["zenoh"]["mode"] = "client"
    name = cfgmod.instance_ports(vc)["name"]
    conf = h.workdir / "vehicle.yaml"
    cfgmod.dump_config(vc, conf, header=f"{name} on {h.veh_ns}")
    h.spawn(h.veh_ns, "controller", "asmc_link.onboard", "--config", str(conf))
    h.spawn(h.veh_ns, "bridge", "asmc_link.bridge", "--config", str(conf))
    h.spawn(h.veh_ns, "sitl", "sitl", "--config", str(conf), "--duration", "inf", "--bus")

    # the GCS host: the vehicle shows up, connected, through both routers
    def listed():
        p = h.gcs_cli("vehicles", "--json")
        if p.returncode != 0:
            return None
        vs = {v["name"]: v for v in _last_json(p)["vehicles"]}
        v = vs.get(name)
        return v if v and v["connected"] and v["flight_state"] is not None else None

    v = h.wait(listed, STEP_TIMEOUT_S, f"`vehicles --json` to list {name} connected")
    assert v["sysid"] == 1 and v["armed"] is False

    snap = h.wait(lambda: (lambda p: p.returncode == 0 and _last_json(p))(h.gcs_cli("watch", "--once", "--json")),
                  STEP_TIMEOUT_S, "`watch --once --json` to succeed")
    state = snap["vehicles"][name]
    assert state, snap
    assert "attitude" in json.dumps(state), state

    arm = h.gcs_cli("arm", "--vehicle", name, "--json")
    assert arm.returncode == 0, arm.stdout + arm.stderr
    h.wait(lambda: (lambda p: p.returncode == 0 and
                    any(x["name"] == name and x["armed"] for x in _last_json(p)["vehicles"]))(
        h.gcs_cli("vehicles", "--json")), STEP_TIMEOUT_S, f"{name} armed")
    disarm = h.gcs_cli("disarm", "--vehicle", name, "--json")
    assert disarm.returncode == 0, disarm.stdout + disarm.stderr
    h.wait(lambda: (lambda p: p.returncode == 0 and
                    any(x["name"] == name and x["armed"] is False for x in _last_json(p)["vehicles"]))(
        h.gcs_cli("vehicles", "--json")), STEP_TIMEOUT_S, f"{name} disarmed")
    h.check_alive()
    assert time.monotonic() - t0 < 40.0
