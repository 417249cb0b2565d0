"""A locked-down Zenoh bus on loopback: TLS, mTLS, user/password and the ACL of `asmc-gcs router`.

Real `python -m gcs router` processes on free TCP ports and real Zenoh sessions (no mocks); the ACL test flies
a real vehicle (simulator, controller, bridge) through the router. Every wait is on an event (a printed line,
a sample, a liveliness reply) with a deadline; the absence checks rely on per-link ordering (a denied sample
sent before an allowed one would have arrived first).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from asmc_link.common import bus
from gcs.station import router as grouter
from gcs.testkit import free_tcp_port

pytestmark = pytest.mark.faults  # python -m pytest -m faults: the whole fault-injection suite

pytest.importorskip("cryptography")

ROOT = Path(__file__).resolve().parents[2]
CLIENTS = ("mambo1", "mambo2", "gcs", "gcs-ro")


# ---- helpers ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> dict[str, str]:
    from gcs.station.certs import make_certs

    return make_certs(tmp_path_factory.mktemp("certs"), CLIENTS)


class Router:
    def __init__(self, proc: subprocess.Popen, endpoint: str, banner: str):
        self.proc, self.endpoint, self.banner = proc, endpoint, banner


@contextlib.contextmanager
def run_router(*args: str, scheme: str = "tls", timeout: float = 15.0):
    """`python -m gcs router --listen <scheme>/127.0.0.1:<free port> ARGS` until its 'listening on' line."""
    endpoint = f"{scheme}/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "router", "--listen", endpoint, *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: queue.SimpleQueue = queue.SimpleQueue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stderr] + [lines.put(None)],
                     daemon=True).start()
    try:
        end = time.monotonic() + timeout
        seen = []
        while True:
            try:
                line = lines.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"router did not start within {timeout} s: {''.join(seen)}")
            if line is None:
                pytest.fail(f"router exited with {proc.wait()}: {''.join(seen)}")
            seen.append(line)
            if "listening on" in line:
                break
        yield Router(proc, endpoint, line)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def zcfg(endpoint: str, certs: dict | None = None, cert: str | None = None, *, ca: bool = True,
         mode: str = "peer", **extra) -> dict:
    """A zenoh: section for a process connecting to ``endpoint`` (cert: a client certificate's name)."""
    tls = {"root_ca": certs["ca"] if certs and ca else "",
           "cert": certs[cert] if cert else "", "key": certs[f"{cert}_key"] if cert else ""}
    return {"mode": mode, "listen": [], "connect": [endpoint], "tls": tls, **extra}


@contextlib.contextmanager
def session(zc: dict):
    s = bus.open_session(zc)
    try:
        assert bus.wait_connected(s, 5.0), f"no router after 5 s for {zc['connect']}"
        yield s
    finally:
        s.close()


def refused(zc: dict) -> str:
    """The error of a session that must not get onto the bus (a client fails at once in Zenoh 1.x)."""
    with pytest.raises(zenoh.ZError) as ei:
        s = bus.open_session(zc)
        s.close()
    return str(ei.value)


def exchange(pub: zenoh.Session, sub: zenoh.Session, key: str = "asmc/mambo1/state/attitude",
             timeout: float = 5.0) -> dict:
    """Publish on ``key`` from ``pub`` until ``sub`` receives it (the subscription takes a moment to
    propagate through the router); the received JSON."""
    got: queue.SimpleQueue = queue.SimpleQueue()
    s = sub.declare_subscriber(key, lambda sample: got.put(bus.decode(sample.payload)))
    try:
        end = time.monotonic() + timeout
        n = 0
        while time.monotonic() < end:
            n += 1
            pub.put(key, bus.encode({"n": n}), encoding=bus.JSON)
            try:
                return got.get(timeout=0.05)
            except queue.Empty:
                pass
        pytest.fail(f"no sample on {key} within {timeout} s")
    finally:
        s.undeclare()


# ---- certificates ---------------------------------------------------------------------------------------

def test_certs_command_writes_a_ca_router_and_clients(tmp_path):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    out = subprocess.run([sys.executable, "-m", "gcs", "certs", str(tmp_path / "c"), "--client", "mambo7",
                          "--json"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    files = json.loads(out.stdout)["files"]
    assert set(files) == {"ca", "ca_key", "router", "router_key", "mambo7", "mambo7_key"}
    cert = x509.load_pem_x509_certificate(Path(files["mambo7"]).read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "mambo7"
    router = x509.load_pem_x509_certificate(Path(files["router"]).read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    assert os.stat(files["mambo7_key"]).st_mode & 0o077 == 0  # private keys are 0600
    again = subprocess.run([sys.executable, "-m", "gcs", "certs", str(tmp_path / "c")], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1


def test_certs_command_names_the_missing_package(tmp_path, monkeypatch, capsys):
    from gcs.__main__ import main

    for mod in [m for m in sys.modules if m == "cryptography" or m.startswith("cryptography.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "cryptography", None)  # import cryptography -> ImportError
    assert main(["certs", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'cryptography' package is missing" in err[0], err


# ---- TLS, mTLS, user/password ---------------------------------------------------------------------------

def test_tls_router_lets_clients_with_the_ca_in_and_nobody_else(certs):
    with run_router("--tls-cert", certs["router"], "--tls-key", certs["router_key"]) as r:
        assert "TLS" in r.banner
        with session(zcfg(r.endpoint, certs)) as a, session(zcfg(r.endpoint, certs)) as b:
            assert exchange(a, b)["n"] >= 1
        # the same port, plain TCP: no Zenoh session
        plain = r.endpoint.replace("tls/", "tcp/")
        refused({"mode": "client", "connect": [plain]})
        # TLS without our CA (Zenoh falls back to the public web roots): the router's certificate fails
        refused({"mode": "client", "connect": [r.endpoint]})
        # a peer without the CA opens (peers retry) but never reaches the router
        s = bus.open_session({"mode": "peer", "listen": [], "connect": [r.endpoint]})
        try:
            assert not bus.wait_connected(s, 1.0)
        finally:
            s.close()


def test_mtls_router_refuses_a_client_without_a_certificate(certs):
    with run_router("--tls-cert", certs["router"], "--tls-key", certs["router_key"], "--tls-ca", certs["ca"],
                    "--mtls") as r:
        assert "mTLS" in r.banner
        err = refused(zcfg(r.endpoint, certs))  # the CA, but no client certificate
        assert "Unable to connect" in err
        with session(zcfg(r.endpoint, certs, "mambo1")) as a, session(zcfg(r.endpoint, certs, "gcs")) as b:
            assert exchange(a, b)["n"] >= 1


def test_user_password_right_credentials_in_wrong_ones_out(tmp_path, monkeypatch):
    users = tmp_path / "users.txt"
    users.write_text("mambo1:s3cret-1\ngcs:s3cret-2\n")
    (tmp_path / "gcs.pw").write_text("s3cret-2\n")
    (tmp_path / "bad.pw").write_text("guess\n")
    with run_router("--users", str(users), scheme="tcp") as r:
        assert "user/password" in r.banner
        monkeypatch.setenv(bus.PASSWORD_ENV, "s3cret-1")  # the environment variable ...
        with session(zcfg(r.endpoint, user="mambo1")) as a, \
                session(zcfg(r.endpoint, user="gcs", password_file=str(tmp_path / "gcs.pw"))) as b:  # ... a file
            assert exchange(a, b)["n"] >= 1
        refused(zcfg(r.endpoint, user="gcs", password_file=str(tmp_path / "bad.pw")))
        refused(zcfg(r.endpoint, user="nobody"))  # env password, unknown user
        refused({"mode": "client", "connect": [r.endpoint]})  # no credentials at all
    monkeypatch.delenv(bus.PASSWORD_ENV)
    with pytest.raises(ValueError, match="needs a password"):
        bus.make_config(zcfg("tcp/127.0.0.1:1", user="gcs"))


def test_router_rejects_bad_security_options_in_one_line(tmp_path, certs):
    bad_users = tmp_path / "u.txt"
    bad_users.write_text("no-colon-here\n")
    bad_acl = tmp_path / "acl.yaml"
    bad_acl.write_text("vehicles:\n  mambo1: {crt: mambo1}\n")
    for args, want in [(["--mtls"], "--mtls needs"), (["--tls-cert", certs["router"]], "go together"),
                       (["--users", str(bad_users)], "expected user:password"),
                       (["--acl", str(bad_acl)], "unknown key 'crt'"),
                       (["--listen", "tls/127.0.0.1:1"], "tls/ endpoint needs")]:
        out = subprocess.run([sys.executable, "-m", "gcs", "router", *args], cwd=ROOT, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 2 and want in out.stderr, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1, out.stderr


# ---- access control -------------------------------------------------------------------------------------

ACL = """\
# asmc ACL: vehicles and ground stations by certificate common name
vehicles:
  mambo1: {cert: mambo1}
  mambo2: {cert: mambo2}
ground_stations:
  gcs: {access: command, cert: gcs}
  gcs-ro: {access: read, cert: gcs-ro}
"""


@pytest.fixture
def acl_router(certs, tmp_path):
    acl = tmp_path / "acl.yaml"
    acl.write_text(ACL)
    with run_router("--tls-cert", certs["router"], "--tls-key", certs["router_key"], "--tls-ca", certs["ca"],
                    "--mtls", "--acl", str(acl)) as r:
        assert "ACL" in r.banner
        yield r


def _alive(s: zenoh.Session) -> set[str]:
    return {bus.split_key(r.ok.key_expr)[0] for r in s.liveliness().get("asmc/*/alive", timeout=1.0)
            if r.ok is not None}


def test_acl_a_vehicle_publishes_and_serves_only_its_own_keys(acl_router, certs):
    ep = acl_router.endpoint
    with session(zcfg(ep, certs, "mambo1")) as m1, session(zcfg(ep, certs, "gcs")) as gs:
        got: queue.SimpleQueue = queue.SimpleQueue()
        sub = gs.declare_subscriber("asmc/**", lambda s: got.put(str(s.key_expr)))
        served: queue.SimpleQueue = queue.SimpleQueue()
        q_other = m1.declare_queryable("asmc/mambo2/cmd/**", lambda q: (served.put(str(q.key_expr)),
                                                                        q.reply(str(q.key_expr), b"{}")))
        t_other = m1.liveliness().declare_token("asmc/mambo2/alive")
        t_own = m1.liveliness().declare_token("asmc/mambo1/alive")
        # mambo1 impersonates mambo2 first, then publishes its own; per-link order makes the check exact
        end, keys = time.monotonic() + 5.0, []
        while "asmc/mambo1/state/attitude" not in keys and time.monotonic() < end:
            m1.put("asmc/mambo2/state/attitude", b"{}", encoding=bus.JSON)
            m1.put("asmc/mambo2/event", b"{}", encoding=bus.JSON)
            m1.put("asmc/mambo1/state/attitude", b"{}", encoding=bus.JSON)
            with contextlib.suppress(queue.Empty):
                keys.append(got.get(timeout=0.05))
        while not got.empty():
            keys.append(got.get())
        assert "asmc/mambo1/state/attitude" in keys
        assert not [k for k in keys if k.startswith("asmc/mambo2/")], keys
        # its liveliness token for itself is seen, the one for mambo2 is not
        end = time.monotonic() + 5.0
        while "mambo1" not in (alive := _alive(gs)) and time.monotonic() < end:
            pass
        assert alive == {"mambo1"}
        # its queryable for mambo2's commands was never declared to the bus: a command to mambo2 gets nothing
        assert list(gs.get("asmc/mambo2/cmd/arm", timeout=1.0)) == []
        assert served.empty()
        for d in (sub, q_other, t_other, t_own):
            d.undeclare()


def test_acl_read_only_gs_sees_a_real_vehicle_but_cannot_command_it(acl_router, certs, tmp_path):
    """A real vehicle (simulator with ground truth, controller, bridge) on the locked-down bus: the read-only
    ground station gets state and truth, its command and param set are denied, the full one commands."""
    from asmc_link.common import config as cfgmod
    from asmc_link.common.config import load_config
    from gcs.session.sim import Fleet, vehicle_configs
    from gcs.station.client import CommandTimeout, GcsError, GroundStation
    from gcs.testkit import _distinct_udp_ports

    ep = acl_router.endpoint
    cfg = load_config(scenario="hover-short", overrides=[f"zenoh.tls.root_ca={certs['ca']}",
                                                          f"zenoh.tls.cert={certs['mambo1']}",
                                                          f"zenoh.tls.key={certs['mambo1_key']}"])
    hil, api, gcs_port = _distinct_udp_ports(3)
    cfgs = vehicle_configs(cfg, 1, ep, ports=[(hil, api)], gcs_port=gcs_port)
    assert cfgmod.instance_ports(cfgs[0])["name"] == "mambo1"
    launcher = Fleet(cfgs, [tmp_path / "mambo1"])
    full = GroundStation(zcfg(ep, certs, "gcs"), command_timeout_s=10.0)
    ro = GroundStation(zcfg(ep, certs, "gcs-ro"), command_timeout_s=2.0)
    try:
        launcher.start()
        full.open()
        ro.open()
        launcher.wait_ready(full, timeout=25.0)
        # read-only: state (the bridge's latest first), ground truth, liveliness
        att = ro.wait_for("mambo1", "attitude", timeout=5.0)
        assert "roll_rad" in att
        truth = ro.wait_for("mambo1", "sim/truth", timeout=5.0)
        assert truth
        assert ro.live_vehicles(timeout=1.0) == ["mambo1"]
        t0 = time.monotonic()
        with pytest.raises(CommandTimeout, match="denied or no reply"):
            ro.command("mambo1", "arm", timeout=2.0)
        with pytest.raises(GcsError, match="denied or no reply"):
            ro.param_set("mambo1", "TKO_ALT", 0.7, timeout=2.0)
        assert time.monotonic() - t0 < 10.0
        # the same through the CLI, configured with --set zenoh.tls.* (exit 3: no answer)
        cli = subprocess.run([sys.executable, "-m", "gcs", "arm", "--vehicle", "mambo1", "--zenoh", ep,
                              "--timeout", "2", "--set", f"zenoh.tls.root_ca={certs['ca']}",
                              "--set", f"zenoh.tls.cert={certs['gcs-ro']}",
                              "--set", f"zenoh.tls.key={certs['gcs-ro_key']}"],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert cli.returncode == 3 and "denied or no reply" in cli.stderr, (cli.returncode, cli.stderr)
        assert ro.wait_for("mambo1", "heartbeat", timeout=3.0)["armed"] is False
        # the full ground station's command reaches the vehicle, and the read-only one sees the result
        reply = full.command("mambo1", "arm")
        assert reply["ok"] and reply["result_name"] == "ACCEPTED"
        ro.wait_for("mambo1", "heartbeat", lambda h: h["armed"] is True, timeout=5.0)
        assert full.param_set("mambo1", "TKO_ALT", 0.7)["value"] == pytest.approx(0.7)
        full.command("mambo1", "disarm")
    finally:
        ro.close()
        full.close()
        launcher.stop()
    assert not [c for c in launcher.children if c.proc.poll() is None]


def test_acl_passthrough_of_zenoh_json5(certs, tmp_path):
    """Zenoh's own access_control JSON5 (comments, trailing commas) goes through as it stands."""
    acl = tmp_path / "acl.json5"
    acl.write_text("""{
      // only gcs may subscribe, only mambo1 may put under asmc/mambo1
      access_control: {
        enabled: true, default_permission: "deny",
        rules: [
          {id: "pub", permission: "allow", messages: ["put"], flows: ["ingress"], key_exprs: ["asmc/mambo1/**"]},
          {id: "sub", permission: "allow", messages: ["declare_subscriber", "put"], key_exprs: ["asmc/**"]},
        ],
        subjects: [{id: "m1", cert_common_names: ["mambo1"]}, {id: "gs", cert_common_names: ["gcs"]}],
        policies: [{rules: ["pub"], subjects: ["m1"]}, {rules: ["sub"], subjects: ["gs"]}],
      },
    }""")
    assert grouter.load_acl(str(acl))["policies"][0]["subjects"] == ["m1"]
    with run_router("--tls-cert", certs["router"], "--tls-key", certs["router_key"], "--tls-ca", certs["ca"],
                    "--mtls", "--acl", str(acl)) as r:
        with session(zcfg(r.endpoint, certs, "mambo1")) as m1, session(zcfg(r.endpoint, certs, "gcs")) as gs:
            assert exchange(m1, gs)["n"] >= 1


def test_acl_translation_shape():
    z = grouter.translate_acl({"vehicles": {"mambo1": None, "mambo2": {"user": ["m2", "m2b"]}},
                               "ground_stations": [{"name": "viewer", "access": "read"}]})
    assert z["enabled"] is True and z["default_permission"] == "deny"
    subj = {s["id"]: s for s in z["subjects"]}
    # no cert/user given: the name is matched as a certificate common name or as a user name
    assert subj["vehicle:mambo1:0"]["cert_common_names"] == ["mambo1"]
    assert subj["vehicle:mambo1:1"]["usernames"] == ["mambo1"]
    assert subj["vehicle:mambo2:0"] == {"id": "vehicle:mambo2:0", "usernames": ["m2", "m2b"]}
    rules = {r["id"]: r for r in z["rules"]}
    assert rules["vehicle:mambo2"]["key_exprs"] == ["asmc/mambo2/**"]
    assert rules["vehicle:mambo2"]["flows"] == ["ingress"]
    viewer = next(p for p in z["policies"] if p["id"] == "policy-gs:viewer")
    assert "gs-no-command" in viewer["rules"] and "gs-command" not in viewer["rules"]
    with pytest.raises(grouter.RouterConfigError, match="access"):
        grouter.translate_acl({"ground_stations": {"x": {"access": "write"}}})
    # Zenoh accepts the translated object
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(z))


# ---- client config keys -----------------------------------------------------------------------------------

def test_zenoh_config_keys_translate_to_zenoh_tls_and_usrpwd(certs, tmp_path):
    from asmc_link.common.config import load_config

    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    zc = load_config(overrides=[f"zenoh.tls.root_ca={certs['ca']}", f"zenoh.tls.cert={certs['gcs']}",
                                f"zenoh.tls.key={certs['gcs_key']}", "zenoh.tls.verify_name=false",
                                "zenoh.user=gcs", f"zenoh.password_file={pw}"])["zenoh"]
    conf = bus.make_config(zc)
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == certs["ca"]
    assert tls["connect_certificate"] == certs["gcs"] and tls["connect_private_key"] == certs["gcs_key"]
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is False
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == "gcs"
    # a secured peer with no listen endpoint is a client of the router, with no listener of its own
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("listen/endpoints")) in ([], {})
    with pytest.raises(ValueError, match="no such file"):
        bus.make_config({**zc, "tls": {**zc["tls"], "root_ca": str(tmp_path / "missing.pem")}})


# ---- loopback only by default ---------------------------------------------------------------------------

def _sockets_of(pid: int) -> list[tuple[str, str, str]]:
    """(proto, local address, state) of every TCP listener and UDP socket of process ``pid`` (from /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            f = line.split()
            if f[9] not in inodes:
                continue
            if proto.startswith("tcp") and f[3] != "0A":  # TCP: listeners only (connections are outbound)
                continue
            out.append((proto, _addr(f[1], proto.endswith("6")), f[3]))
    return out


def _addr(hexaddr: str, v6: bool) -> str:
    import ipaddress

    host, port = hexaddr.split(":")
    raw = bytes.fromhex(host)
    if v6:
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
        ip = ipaddress.IPv6Address(raw)
        ip = ip.ipv4_mapped or ip
    else:
        ip = ipaddress.IPv4Address(raw[::-1])
    return f"{ip}:{int(port, 16)}"


def test_defaults_bind_only_loopback(certs):
    from asmc_link.common.config import load_config
    from gcs.testkit import start_fleet

    # the router's default endpoints, plain and TLS
    assert grouter.router_zenoh_cfg()["listen"] == ["tcp/127.0.0.1:7447"]
    assert grouter.router_zenoh_cfg(tls_cert=certs["router"], tls_key=certs["router_key"])["listen"] == \
        ["tls/127.0.0.1:7447"]
    # a peer's automatic listener (bridge, GS, simulator truth publisher on the default zenoh: section)
    zc = load_config()["zenoh"]
    assert zc["listen"] == [] and zc["connect"] == ["tcp/127.0.0.1:7447"]
    assert json.loads(bus.make_config(zc).get_json("listen/endpoints")) == [bus.LOOPBACK_ANY_PORT]
    assert load_config()["links"]["host"] == "127.0.0.1"

    def only_loopback(pid: int, who: str) -> list:
        socks = _sockets_of(pid)
        bad = [s for s in socks if not s[1].startswith(("127.", "::1"))]
        assert not bad, f"{who} (pid {pid}) binds beyond loopback: {bad} (all: {socks})"
        return socks

    # a real router process, and a real vehicle (controller, bridge, simulator) on the default config
    with run_router(scheme="tcp") as r:
        assert [s[1] for s in only_loopback(r.proc.pid, "router") if s[0].startswith("tcp")] == \
            [r.endpoint.split("/", 1)[1]]
    with start_fleet(1) as fleet:
        roles = {}
        for c in fleet.launcher.children:
            roles[c.name] = only_loopback(c.proc.pid, c.name)
        assert set(roles) == {"controller", "bridge", "simulator"}
        assert any(p.startswith("udp") for p, _, _ in roles["controller"])  # it does have UDP sockets
        assert any(p.startswith("tcp") for p, _, _ in roles["bridge"])  # the peer's own loopback listener
        only_loopback(os.getpid(), "the test's ground station")
