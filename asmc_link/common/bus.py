"""The Zenoh bus of asmc-link (docs/architecture.md, section 5): sessions, key names, JSON payloads.

Key space, per vehicle name ``<v>`` (``mambo<i+1>`` unless configured)::

    asmc/<v>/state/<topic>   JSON, topics in STATE_TOPICS
    asmc/<v>/sim/truth       JSON, the simulator's ground truth (SITL only)
    asmc/<v>/event           JSON, status text, command results, mode / armed / link changes
    asmc/<v>/cmd/<name>      queryable (the bridge), reply = the vehicle's answer
    asmc/<v>/param/<NAME>    queryable (the bridge): get, set (payload), param/** lists
    asmc/<v>/mav_raw/out     every MAVLink frame from the vehicle, application/octet-stream;
                             attachment = 8-byte big-endian wall time in microseconds (the tlog prefix)
    asmc/<v>/alive           liveliness token of the bridge

Rule for every program on the bus: Zenoh callbacks only enqueue (``Inbox``); the work happens in the
program's own threads. A callback runs on a Zenoh thread and holding it up stalls the whole session.
"""

from __future__ import annotations

import json
import math
import os
import queue
import struct
import time
from typing import Any

import zenoh

ROOT = "asmc"
STATE_TOPICS = ("attitude", "altitude", "position", "motors", "control", "estimate", "status", "heartbeat")
JSON = zenoh.Encoding.APPLICATION_JSON
OCTETS = zenoh.Encoding.APPLICATION_OCTET_STREAM
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"


# ---- sessions -----------------------------------------------------------------------------------------

PASSWORD_ENV = "ASMC_ZENOH_PASSWORD"
TLS_KEY = "transport/link/tls"


def _secured(zenoh_cfg: dict) -> bool:
    tls = zenoh_cfg.get("tls") or {}
    return bool(tls.get("root_ca") or tls.get("cert") or zenoh_cfg.get("user"))


def _read_password(zenoh_cfg: dict) -> str:
    path = zenoh_cfg.get("password_file") or ""
    if path:
        try:
            with open(path, encoding="utf-8") as f:
                pw = f.readline().rstrip("\r\n")
        except OSError as e:
            raise ValueError(f"zenoh.password_file = {path!r}: cannot read it ({e.strerror or e})") from None
        if not pw:
            raise ValueError(f"zenoh.password_file = {path!r}: the first line (the password) is empty")
        return pw
    pw = os.environ.get(PASSWORD_ENV, "")
    if not pw:
        raise ValueError(f"zenoh.user = {zenoh_cfg.get('user')!r} needs a password: set zenoh.password_file "
                         f"or the {PASSWORD_ENV} environment variable")
    return pw


def security_keys(zenoh_cfg: dict) -> dict[str, Any]:
    """The Zenoh config keys (path -> value) of the ``zenoh.tls`` and ``zenoh.user`` settings.

    ``tls.root_ca`` checks the router's certificate (and, on a listener, the clients'); ``tls.cert`` and
    ``tls.key`` are this process's own identity, presented to the router (mTLS: the ACL's certificate common
    name) and used by its own TLS listeners; ``tls.mtls`` (default: true when a certificate is given) makes
    this process's TLS listeners require client certificates; ``tls.verify_name`` false skips the check that
    the router's certificate names the host connected to. ``user`` with ``password_file`` (or the
    ``ASMC_ZENOH_PASSWORD`` variable; never put a password in a config file) is Zenoh's user/password
    authentication (the ACL's username).
    """
    keys: dict[str, Any] = {}
    tls = zenoh_cfg.get("tls") or {}
    cert, key = tls.get("cert") or "", tls.get("key") or ""
    if bool(cert) != bool(key):
        raise ValueError("zenoh.tls.cert and zenoh.tls.key go together: set both or neither")
    for name in ("root_ca", "cert", "key"):
        path = tls.get(name) or ""
        if path and not os.path.isfile(path):
            raise ValueError(f"zenoh.tls.{name} = {path!r}: no such file")
    if tls.get("root_ca"):
        keys[f"{TLS_KEY}/root_ca_certificate"] = os.path.abspath(tls["root_ca"])
    if cert:
        cert, key = os.path.abspath(cert), os.path.abspath(key)
        keys.update({f"{TLS_KEY}/connect_certificate": cert, f"{TLS_KEY}/connect_private_key": key,
                     f"{TLS_KEY}/listen_certificate": cert, f"{TLS_KEY}/listen_private_key": key})
    mtls = tls.get("mtls")
    if mtls is None:
        mtls = bool(cert)
    if mtls:
        keys[f"{TLS_KEY}/enable_mtls"] = True
    if tls.get("verify_name") is False:
        keys[f"{TLS_KEY}/verify_name_on_connect"] = False
    user = zenoh_cfg.get("user") or ""
    if user:
        keys["transport/auth/usrpwd/user"] = user
        keys["transport/auth/usrpwd/password"] = _read_password(zenoh_cfg)
    return keys


def make_config(zenoh_cfg: dict, mode_override: str | None = None) -> zenoh.Config:
    """A zenoh.Config from the ``zenoh:`` section: mode, listen and connect endpoints, multicast scouting
    off, the security settings (``tls``, ``user``, ``password_file``: see ``security_keys``), then every key
    of ``zenoh_cfg['config']`` inserted as it stands (keys are Zenoh config paths such as
    ``transport/unicast/max_links``; values are any JSON value).

    A peer with no listen endpoint listens on ``tcp/127.0.0.1:<any free port>``: other peers learn it by
    gossip through the peer they connect to, so every process on the machine reaches every other one
    directly while nothing binds beyond loopback (docs/architecture.md, section 2). A secured peer (``tls.root_ca``,
    ``tls.cert`` or ``user`` set) with no listen endpoint runs as a Zenoh *client* of the router instead: a
    listener of its own would let local processes past the router's authentication and access control, and
    a Zenoh 1.9+ router no longer forwards between peers that are not linked to each other (failover
    brokering is gone). A client needs the router up when it opens (Zenoh fails at once otherwise).
    """
    mode = mode_override or zenoh_cfg.get("mode", "peer")
    listen = list(zenoh_cfg.get("listen") or [])
    connect = list(zenoh_cfg.get("connect") or [])
    if not listen and mode == "peer":
        if _secured(zenoh_cfg):
            mode = "client"
        else:
            listen = [LOOPBACK_ANY_PORT]
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for key, value in security_keys(zenoh_cfg).items():
        conf.insert_json5(key, json.dumps(value))
    for key, value in (zenoh_cfg.get("config") or {}).items():
        try:
            conf.insert_json5(str(key), json.dumps(value))
        except Exception as e:  # zenoh raises ZError with the reason
            raise ValueError(f"zenoh.config.{key}: rejected by Zenoh: {e}") from None
    return conf


def open_session(zenoh_cfg: dict, mode_override: str | None = None) -> zenoh.Session:
    """Open a Zenoh session for the ``zenoh:`` configuration section (see ``make_config``)."""
    return zenoh.open(make_config(zenoh_cfg, mode_override))


def wait_connected(session: zenoh.Session, timeout_s: float) -> bool:
    """Wait until the session has a peer or router (True), or the timeout passes (False)."""
    end = time.monotonic() + timeout_s
    while True:
        info = session.info
        if list(info.peers_zid()) or list(info.routers_zid()):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)


# ---- payloads -----------------------------------------------------------------------------------------

def _clean(obj: Any) -> Any:
    """JSON has no NaN or infinity: they become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False)  # json.dumps with these builds one per call


def encode(obj: Any) -> bytes:
    """A JSON payload (UTF-8, compact, NaN -> null). Publish it with ``encoding=bus.JSON``."""
    try:
        return _JSON.encode(obj).encode()
    except ValueError:
        return _JSON.encode(_clean(obj)).encode()


def decode(payload: Any) -> Any:
    """The JSON value of a payload (zenoh.ZBytes, bytes or str); None for an empty payload."""
    if payload is None:
        return None
    if isinstance(payload, zenoh.ZBytes):
        payload = payload.to_bytes()
    if isinstance(payload, str):
        payload = payload.encode()
    if not payload:
        return None
    return json.loads(payload)


def wall_us_attachment(wall_s: float) -> bytes:
    """The attachment of a mav_raw sample: wall time, microseconds, 8 bytes big-endian (as in a tlog)."""
    return struct.pack(">Q", int(wall_s * 1e6))


def wall_us_from_attachment(att: Any) -> int | None:
    if att is None:
        return None
    b = att.to_bytes() if isinstance(att, zenoh.ZBytes) else bytes(att)
    return struct.unpack(">Q", b)[0] if len(b) == 8 else None


# ---- keys ---------------------------------------------------------------------------------------------

def vehicle_root(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}"


def state_key(vehicle: str, topic: str) -> str:
    return f"{ROOT}/{vehicle}/state/{topic}"


def truth_key(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/sim/truth"


def event_key(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/event"


def cmd_key(vehicle: str, name: str) -> str:
    return f"{ROOT}/{vehicle}/cmd/{name}"


def param_key(vehicle: str, name: str) -> str:
    return f"{ROOT}/{vehicle}/param/{name}"


def raw_out_key(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/mav_raw/out"


def alive_key(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/alive"


def topic_key(vehicle: str, topic: str) -> str:
    """Key of a subscribable topic: a state topic name, ``event``, ``sim/truth``, ``mav_raw/out`` or
    ``state/*`` / ``**`` style wildcards; ``vehicle`` may be ``*``."""
    if topic in ("event", "sim/truth", "mav_raw/out", "alive") or topic.startswith(("state/", "sim/")):
        return f"{ROOT}/{vehicle}/{topic}"
    return state_key(vehicle, topic)


def split_key(key: Any) -> tuple[str, str]:
    """(vehicle, rest) of an ``asmc/<vehicle>/<rest>`` key; rest is e.g. ``state/attitude``."""
    parts = str(key).split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        return "", str(key)
    return parts[1], parts[2]


# ---- callbacks only enqueue ---------------------------------------------------------------------------

class Inbox:
    """A thread-safe queue whose ``put`` is the Zenoh callback: the callback does nothing else.

    ``tag`` is put alongside each item so one inbox can serve several declarations.
    """

    def __init__(self) -> None:
        self.q: queue.SimpleQueue = queue.SimpleQueue()

    def callback(self, tag: Any = None):
        put = self.q.put

        def cb(item: Any) -> None:
            put((tag, item))

        return cb

    def get(self, timeout: float | None = None) -> tuple[Any, Any] | None:
        try:
            return self.q.get(timeout=timeout)
        except queue.Empty:
            return None

    def put(self, tag: Any, item: Any) -> None:
        self.q.put((tag, item))


def reply_json(query: zenoh.Query, key: str, obj: Any) -> None:
    query.reply(key, encode(obj), encoding=JSON)


def reply_error(query: zenoh.Query, error: str, message: str, **extra: Any) -> None:
    """A ``reply_err`` with JSON ``{"error": <kind>, "message": <one line>, ...}``."""
    query.reply_err(encode({"error": error, "message": message, **extra}), encoding=JSON)


def finish(query: zenoh.Query) -> None:
    """Finalize a query (the querier's get ends once every queryable finalized)."""
    try:
        query.drop()
    except Exception:
        pass
