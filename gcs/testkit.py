"""A pytest kit for telemetry-driven tests against real simulated vehicles (the pytest plugin ``asmc_link``,
registered through the ``pytest11`` entry point, so installing asmc-link makes these fixtures available).

    def test_climbs(asmc_vehicle):
        v = asmc_vehicle                                   # simulator + controller + bridge, real time
        v.command("arm")
        v.command("takeoff", altitude_m=0.5)
        v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.5) < 0.05, timeout=15)
        v.param_set("ASMC_Z_LAM", 2.5)

    def test_two(asmc_fleet):
        a, b = asmc_fleet(2)                               # mambo1, mambo2 on one bus

Everything runs for real: the processes of ``asmc-gcs sim`` (gcs.session.sim.Fleet: per vehicle ``python -m sitl``
in real time, ``python -m asmc_link.onboard.controller`` with ``run.autostart=false``, its own ``python -m
asmc_link.bridge``), UDP ports found by binding port 0 on loopback, a free TCP port for Zenoh where the
fixture's GroundStation listens and the bridges connect. Teardown stops every child (SIGINT, then SIGKILL after
the grace period) and closes the session: no process or port is left.

Fixtures: ``asmc_fleet`` (a factory ``asmc_fleet(n=1, scenario="hover-short", overrides=(), speed=None)``,
function scope), ``asmc_vehicle`` (one vehicle, function scope), ``asmc_module_fleet`` (the factory, module
scope, for tests that can share vehicles). ``start_fleet(...)`` is the same as a context manager, for fixtures
of any scope.

Handles: ``Fleet`` (``.gcs``, ``.endpoint``, ``.vehicles``, ``fleet[0]`` / ``fleet["mambo2"]``, ``.cli(...)``)
and ``Vehicle`` (``.gcs``, ``.name``, ``.sysid``, ``.command(name, **args)`` -> the ACK reply or a
gcs.station.client error, ``.wait_for(topic, predicate, timeout)``, ``.latest(topic)``, ``.status()``,
``.param_get(name)`` -> value, ``.param_set(name, value)`` -> the value the vehicle echoed, ``.cli(...)``:
run ``python -m gcs ...`` against this vehicle, ``.log(process)``).
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

DEFAULT_SCENARIO = "hover-short"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _distinct_udp_ports(k: int) -> list[int]:
    out: list[int] = []
    while len(out) < k:
        p = free_udp_port()
        if p not in out:
            out.append(p)
    return out


class Vehicle:
    """One simulated vehicle on the fixture's bus."""

    def __init__(self, fleet: Fleet, slot):
        self.fleet = fleet
        self.slot = slot
        self.name: str = slot.name
        self.sysid: int = slot.sysid
        self.instance: int = slot.instance
        self.hil_port: int = slot.hil_port
        self.api_port: int = slot.api_port  # free for a MAVSDK/pymavlink program (udpin), as in PX4 SITL
        self.onboard_port: int = slot.onboard_port  # the bridge's
        self.gcs_port: int = slot.gcs_port
        self.dir: Path = slot.dir

    @property
    def gcs(self):
        return self.fleet.gcs

    @property
    def endpoint(self) -> str:
        return self.fleet.endpoint

    def command(self, name: str, timeout: float | None = None, **args: Any) -> dict:
        """A bus command (arm, disarm, takeoff(altitude_m), land, setpoint(altitude_m, roll_rad, ...),
        mission_start, ...): the vehicle's accepted reply, or CommandDenied / CommandTimeout / BadCommand."""
        return self.gcs.command(self.name, name, timeout=timeout, **args)

    def wait_for(self, topic: str, predicate: Callable[[dict], bool] | None = None, timeout: float = 5.0,
                 what: str | None = None) -> dict:
        """The first sample of asmc/<v>/state/<topic> (the latest included) with ``predicate`` true."""
        self.fleet.check_alive()
        try:
            return self.gcs.wait_for(self.name, topic, predicate, timeout=timeout, what=what)
        except TimeoutError:
            self.fleet.check_alive()
            raise

    def latest(self, topic: str, timeout: float = 1.0) -> dict | None:
        return self.gcs.latest(self.name, topic, timeout=timeout)

    def status(self) -> dict:
        st = self.latest("status")
        if st is None:
            raise AssertionError(f"{self.name}: no status on the bus")
        return st

    def param_get(self, name: str) -> float:
        return self.gcs.param_get(self.name, name)["value"]

    def param_set(self, name: str, value: float) -> float:
        return self.gcs.param_set(self.name, name, value)["value"]

    def cli(self, *args: str, timeout: float = 60.0, vehicle: bool = True) -> subprocess.CompletedProcess:
        """``python -m gcs ARGS --zenoh <this bus> [--vehicle <this vehicle>]``, captured."""
        extra = ["--vehicle", self.name] if vehicle else []
        return self.fleet.cli(*args, *extra, timeout=timeout)

    def log(self, process: str = "controller") -> str:
        """The stderr log of this vehicle's ``controller``, ``bridge`` or ``sitl``."""
        try:
            return (self.dir / f"{process}.log").read_text(errors="replace")
        except OSError:
            return ""

    def __repr__(self) -> str:
        return f"<asmc Vehicle {self.name} sysid {self.sysid} on {self.endpoint}>"


class Fleet:
    """The vehicles of one start_fleet, their bus and their processes."""

    def __init__(self, launcher, gcs, endpoint: str, workdir: Path):
        self.launcher = launcher
        self.gcs = gcs
        self.endpoint = endpoint
        self.workdir = workdir
        self.vehicles = [Vehicle(self, s) for s in launcher.slots]

    def __iter__(self) -> Iterator[Vehicle]:
        return iter(self.vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    def __getitem__(self, key: int | str) -> Vehicle:
        if isinstance(key, str):
            for v in self.vehicles:
                if v.name == key:
                    return v
            raise KeyError(key)
        return self.vehicles[key]

    def check_alive(self) -> None:
        """Fail the test (with the child's last error line) if any process of the fleet died."""
        from gcs.session.sim import Fleet as Launcher

        d = self.launcher.dead()
        if d is not None:
            pytest.fail(Launcher.death_line(d[1]) + "\n" + d[1].log_path.read_text(errors="replace")[-2000:],
                        pytrace=False)

    def cli(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """``python -m gcs ARGS --zenoh <this bus>``, captured (text)."""
        cmd = [sys.executable, "-m", "gcs", *args, "--zenoh", self.endpoint]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)

    @property
    def pids(self) -> list[int]:
        return [c.proc.pid for c in self.launcher.children]

    def leftovers(self) -> list[int]:
        """Pids of this fleet's children still running."""
        return [c.proc.pid for c in self.launcher.children if c.proc.poll() is None]


class GcsTap:
    """A raw ground-station socket on a vehicle's GCS port, for tests and benchmarks that send hand-made,
    hostile or flooding traffic (a pymavlink parser in a thread): learns the controller's GCS-link address from
    its frames, keeps the latest SYS_STATUS, counts the vehicle's frames by type, PARAM_VALUE by name
    (``counts[("PARAM_VALUE", name)]``) and COMMAND_ACK by target system (``acks_to``); ``on_message(m)`` sees
    every frame of the vehicle, under the tap's lock."""

    def __init__(self, port: int, sysid: int, on_message: Callable[[Any], None] | None = None):
        from asmc_link.common.mavio import RxStats, mavlink, new_mav

        self.sysid = sysid
        self.on_message = on_message
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.mav = new_mav(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self.rx = RxStats()
        self.cv = threading.Condition()
        self.vehicle_addr: tuple[str, int] | None = None
        self.sys_status = None
        self.counts: Counter = Counter()  # message type, and ("PARAM_VALUE", name)
        self.acks_to: Counter = Counter()  # COMMAND_ACK by target system
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from asmc_link.common.mavio import parse_datagram

        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            msgs = parse_datagram(self.mav, data, self.rx)
            with self.cv:
                for m in msgs:
                    if m.get_srcSystem() != self.sysid:
                        continue
                    self.vehicle_addr = addr
                    t = m.get_type()
                    self.counts[t] += 1
                    if t == "SYS_STATUS":
                        self.sys_status = m
                    elif t == "PARAM_VALUE":
                        self.counts[("PARAM_VALUE", m.param_id)] += 1
                    elif t == "COMMAND_ACK":
                        self.acks_to[m.target_system] += 1
                    if self.on_message is not None:
                        self.on_message(m)
                self.cv.notify_all()

    def wait(self, pred, timeout: float, what: str):
        end = time.monotonic() + timeout
        with self.cv:
            while True:
                got = pred(self)
                if got:
                    return got
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for {what} "
                                         f"(SYS_STATUS {self.sys_status}, counts {dict(self.counts)})")
                self.cv.wait(left)

    def wait_addr(self, timeout: float = 10.0) -> tuple[str, int]:
        """The controller's GCS-link address, once it sent a frame here."""
        return self.wait(lambda t: t.vehicle_addr, timeout, "a frame from the controller's GCS link")

    def fresh_sys_status(self, timeout: float = 5.0):
        """The next SYS_STATUS (1 Hz)."""
        n = self.counts["SYS_STATUS"]
        self.wait(lambda t: t.counts["SYS_STATUS"] > n, timeout, "a SYS_STATUS")
        return self.sys_status

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


FLOOD_READ_PARAM, FLOOD_SET_PARAM = "ASMC_Z_LAM", "TKO_ALT"


def setpoint_param_flood(sysid: int, altitude_m: float, n: int = 400) -> list[bytes]:
    """A load for the GCS link that changes nothing: altitude setpoints at ``altitude_m``, level attitude
    setpoints, PARAM_REQUEST_READ of FLOOD_READ_PARAM and PARAM_SET of FLOOD_SET_PARAM to ``altitude_m`` (set it
    as the takeoff altitude), in turn; pymavlink frames with rising sequence numbers."""
    from asmc_link.common.mavio import mavlink as M
    from asmc_link.common.mavio import new_mav, pack

    tx = new_mav(255, M.MAV_COMP_ID_MISSIONPLANNER)
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            m = tx.set_position_target_local_ned_encode(i, sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111011, 0, 0,
                                                        -altitude_m, 0, 0, 0, 0, 0, 0, 0, 0)
        elif kind == 1:
            m = tx.set_attitude_target_encode(i, sysid, 1, 0b01000111, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
        elif kind == 2:
            m = tx.param_request_read_encode(sysid, 1, FLOOD_READ_PARAM.encode(), -1)
        else:
            m = tx.param_set_encode(sysid, 1, FLOOD_SET_PARAM.encode(), altitude_m, M.MAV_PARAM_TYPE_REAL32)
        out.append(pack(tx, m))
    return out


def send_paced(sock: socket.socket, dst, datagrams: Sequence[bytes], rate_hz: float) -> None:
    """Send at about rate_hz (bursts of a few ms; pacing only, no synchronisation)."""
    t0 = time.perf_counter()
    for i, d in enumerate(datagrams):
        ahead = i / rate_hz - (time.perf_counter() - t0)
        if ahead > 0.002:
            time.sleep(ahead)
        try:
            sock.sendto(d, dst)
        except OSError:  # ICMP unreachable from an earlier datagram, or a full buffer: keep going
            pass


@contextlib.contextmanager
def start_fleet(n: int = 1, *, scenario: str | None = DEFAULT_SCENARIO, overrides: Sequence[str] = (),
                speed: float | None = None, workdir: str | Path | None = None,
                ready_timeout: float = 30.0) -> Iterator[Fleet]:
    """Start n vehicles in real time on a private bus; stop everything on exit."""
    from asmc_link.common.config import load_config
    from gcs.session.sim import Fleet as Launcher
    from gcs.session.sim import FleetError, vehicle_configs
    from gcs.station.client import GroundStation

    ov = list(overrides) + ([f"run.speed={speed}"] if speed is not None else [])
    cfg = load_config(scenario=scenario, overrides=ov)
    wd = Path(tempfile.mkdtemp(prefix="asmc-testkit-")) if workdir is None else Path(workdir)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    ports = _distinct_udp_ports(3 * n + 1)
    cfgs = vehicle_configs(cfg, n, endpoint, ports=[tuple(ports[3 * k:3 * k + 3]) for k in range(n)],
                           gcs_port=ports[-1])
    from asmc_link.common import config as cfgmod

    launcher = Launcher(cfgs, [wd / cfgmod.instance_ports(c)["name"] for c in cfgs])
    gs = GroundStation({**cfg["zenoh"], "listen": [endpoint], "connect": []}).open()
    fleet = Fleet(launcher, gs, endpoint, wd)
    try:
        launcher.start()
        try:
            launcher.wait_ready(gs, timeout=ready_timeout)
        except FleetError as e:
            logs = "\n".join(f"--- {c.log_path}\n{c.log_path.read_text(errors='replace')[-1500:]}"
                             for c in launcher.children)
            pytest.fail(f"asmc testkit: {e}\n{logs}", pytrace=False)
        yield fleet
    finally:
        launcher.stop()
        gs.close()
        left = fleet.leftovers()
        if left:  # stop() kills after the grace period, so this is only a guard
            raise RuntimeError(f"asmc testkit: children still running after teardown: {left}")


def _factory(request) -> Callable[..., Fleet]:
    stack = contextlib.ExitStack()
    request.addfinalizer(stack.close)
    tmp = request.getfixturevalue("tmp_path_factory")

    def make(n: int = 1, **kw: Any) -> Fleet:
        kw.setdefault("workdir", tmp.mktemp("asmc-fleet"))
        return stack.enter_context(start_fleet(n, **kw))

    return make


@pytest.fixture
def asmc_fleet(request) -> Callable[..., Fleet]:
    """Factory: ``asmc_fleet(n=1, scenario="hover-short", overrides=(), speed=None)`` -> Fleet; everything it
    started stops at the end of the test. Process logs go under pytest's tmp_path_factory."""
    return _factory(request)


@pytest.fixture(scope="module")
def asmc_module_fleet(request) -> Callable[..., Fleet]:
    """``asmc_fleet`` shared by a module's tests (stops after the module)."""
    return _factory(request)


@pytest.fixture
def asmc_vehicle(asmc_fleet) -> Vehicle:
    """One simulated vehicle (mambo1), on the ground and disarmed, on a private bus."""
    return asmc_fleet(1)[0]


def wait_until(pred: Callable[[], Any], timeout: float, what: str, every: float = 0.05) -> Any:
    """Poll ``pred`` until it returns something truthy; AssertionError naming ``what`` after ``timeout``."""
    end = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(every)
