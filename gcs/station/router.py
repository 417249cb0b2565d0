"""`asmc-gcs router`: a Zenoh session in router mode, for ground stations and vehicles on several machines.

Each process then points ``zenoh.connect`` at the router (``tcp/<router-host>:7447``); the router forwards
state, events, raw frames, queries and liveliness between them. ``zenohd`` with the same JSON5 keys does the
same where it is installed. Multicast scouting stays off, as everywhere on the asmc bus. By default it listens
on loopback only (``tcp/127.0.0.1:7447``, or ``tls/127.0.0.1:7447`` with a TLS certificate).

A locked-down bus: ``--tls-cert/--tls-key`` (a TLS listener; ``--tls-ca`` and ``--mtls`` to require client
certificates signed by that CA), ``--users FILE`` (Zenoh user/password authentication; one ``user:password``
a line) and ``--acl FILE`` (access control by certificate common name or user name). The ACL file is either
the asmc format below (YAML or JSON) or Zenoh's own ``access_control`` object (JSON5, passed through)::

    default: deny            # messages no rule allows (deny unless you mean it)
    vehicles:                # each vehicle's processes (bridge, simulator truth) may publish, reply,
      mambo1: {cert: mambo1} #   serve queries and hold liveliness tokens only under asmc/<name>/**
      mambo2: {user: mambo2}
    ground_stations:
      gcs:    {access: command, cert: gcs}   # subscribe, read state, command, get/set params
      viewer: {access: read, user: viewer}   # subscribe, read state and liveliness; cmd/**, param/** denied

An entry's ``cert``, ``user`` and ``interface`` (each a name or a list) follow Zenoh's subjects: any item of a
list, every list given (``cert`` AND ``user`` when both are there); with neither ``cert`` nor ``user`` the
entry's name is matched as a certificate common name or as a user name. Processes that match no entry may
connect (if TLS and the user list let them) but send and receive nothing. Zenoh filters by message kind and
key, not by payload: a read-only ground station can therefore not read parameters either (a param get is
the same query as a set, without a payload).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from asmc_link.common import bus

DEFAULT_PORT = 7447
DEFAULT_LISTEN = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)
DEFAULT_TLS_LISTEN = (f"tls/127.0.0.1:{DEFAULT_PORT}",)
R = bus.ROOT

# Zenoh 1.x ACL message kinds (access_control.rules[].messages)
PUB = ["put", "delete"]
DECLARE_SUBS = ["declare_subscriber", "declare_liveliness_subscriber"]


class RouterConfigError(ValueError):
    """A one-line reason: bad TLS files, user list or ACL."""


# ---- the ACL --------------------------------------------------------------------------------------------

def _names(entry: dict, key: str, where: str) -> list[str]:
    v = entry.get(key)
    if v is None:
        return []
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, list) or not items or not all(isinstance(x, str) and x for x in items):
        raise RouterConfigError(f"{where}.{key}: expected a name or a non-empty list of names, got {v!r}")
    return list(items)


def _entries(acl: dict, section: str) -> list[tuple[str, dict]]:
    raw = acl.get(section) or {}
    if isinstance(raw, list):  # [mambo1, {name: mambo2, cert: m2}]
        out: list = []
        for k, item in enumerate(raw):
            if isinstance(item, str):
                out.append((item, {}))
            elif isinstance(item, dict) and isinstance(item.get("name"), str):
                out.append((item["name"], {k2: v for k2, v in item.items() if k2 != "name"}))
            else:
                raise RouterConfigError(f"{section}[{k}]: expected a name or a mapping with 'name', got {item!r}")
        return out
    if not isinstance(raw, dict):
        raise RouterConfigError(f"{section}: expected a mapping of name -> {{cert, user, ...}}, got {raw!r}")
    return [(str(k), v if isinstance(v, dict) else {} if v is None else {"_bad": v}) for k, v in raw.items()]


def _subjects(name: str, entry: dict, where: str) -> list[dict]:
    certs, users = _names(entry, "cert", where), _names(entry, "user", where)
    ifaces = _names(entry, "interface", where)
    base: dict[str, Any] = {"interfaces": ifaces} if ifaces else {}
    if certs or users:
        subj = dict(base)
        if certs:
            subj["cert_common_names"] = certs
        if users:
            subj["usernames"] = users
        return [subj]
    return [{**base, "cert_common_names": [name]}, {**base, "usernames": [name]}]


def translate_acl(acl: dict) -> dict:
    """Zenoh's ``access_control`` object for an asmc ACL (see the module doc)."""
    if not isinstance(acl, dict):
        raise RouterConfigError(f"expected a mapping with 'vehicles' and/or 'ground_stations', got {acl!r}")
    unknown = set(acl) - {"default", "vehicles", "ground_stations"}
    if unknown:
        raise RouterConfigError(f"unknown key {sorted(unknown)[0]!r} (expected default, vehicles, "
                                "ground_stations; or Zenoh's own {access_control: ...})")
    default = acl.get("default", "deny")
    if default not in ("deny", "allow"):
        raise RouterConfigError(f"default: expected deny or allow, got {default!r}")
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    # common to every known process: what it may receive (egress from the router towards it)
    rules.append({"id": "see-bus", "permission": "allow", "flows": ["egress"],
                  "messages": [*PUB, "reply", "liveliness_token", "declare_queryable", *DECLARE_SUBS, "query",
                               "liveliness_query"],
                  "key_exprs": [f"{R}/**"]})
    seen: set[str] = set()

    def add_subjects(kind: str, name: str, entry: dict) -> list[str]:
        where = f"{kind}.{name}"
        if "_bad" in entry:
            raise RouterConfigError(f"{where}: expected a mapping {{cert, user, interface, ...}}, got "
                                    f"{entry['_bad']!r}")
        ids = []
        for k, subj in enumerate(_subjects(name, entry, where)):
            sid = f"{kind}:{name}:{k}"
            subjects.append({"id": sid, **subj})
            ids.append(sid)
        return ids

    for name, entry in _entries(acl, "vehicles"):
        if not name or any(c in name for c in "/*$?# "):
            raise RouterConfigError(f"vehicles: bad vehicle name {name!r} (a plain key chunk)")
        extra = set(entry) - {"cert", "user", "interface", "_bad"}
        if extra:
            raise RouterConfigError(f"vehicles.{name}: unknown key {sorted(extra)[0]!r} (cert, user, interface)")
        if name in seen:
            raise RouterConfigError(f"vehicles.{name}: named twice")
        seen.add(name)
        rid = f"vehicle:{name}"
        rules.append({"id": rid, "permission": "allow", "flows": ["ingress"],
                      "messages": [*PUB, "reply", "declare_queryable", "liveliness_token", *DECLARE_SUBS,
                                   "query", "liveliness_query"],
                      "key_exprs": [f"{R}/{name}/**"]})
        policies.append({"id": f"policy-{rid}", "rules": [rid, "see-bus"],
                         "subjects": add_subjects("vehicle", name, entry)})
    rules.append({"id": "gs-read", "permission": "allow", "flows": ["ingress"],
                  "messages": [*DECLARE_SUBS, "liveliness_query"], "key_exprs": [f"{R}/**"]})
    rules.append({"id": "gs-read-state", "permission": "allow", "flows": ["ingress"], "messages": ["query"],
                  "key_exprs": [f"{R}/*/state/**"]})
    rules.append({"id": "gs-no-command", "permission": "deny", "flows": ["ingress"], "messages": ["query"],
                  "key_exprs": [f"{R}/*/cmd/**", f"{R}/*/param/**", f"{R}/**/cmd/**", f"{R}/**/param/**"]})
    rules.append({"id": "gs-command", "permission": "allow", "flows": ["ingress"], "messages": ["query"],
                  "key_exprs": [f"{R}/**"]})
    for name, entry in _entries(acl, "ground_stations"):
        access = entry.get("access", "read")
        if access not in ("read", "command"):
            raise RouterConfigError(f"ground_stations.{name}.access: expected read or command, got {access!r}")
        extra = set(entry) - {"cert", "user", "interface", "access", "_bad"}
        if extra:
            raise RouterConfigError(f"ground_stations.{name}: unknown key {sorted(extra)[0]!r} "
                                    "(access, cert, user, interface)")
        granted = ["see-bus", "gs-read", "gs-read-state"]
        granted += ["gs-command"] if access == "command" else ["gs-no-command"]
        policies.append({"id": f"policy-gs:{name}", "rules": granted,
                         "subjects": add_subjects("gs", name, entry)})
    if not policies:
        raise RouterConfigError("no vehicles and no ground_stations: the ACL would deny everything")
    return {"enabled": True, "default_permission": default, "rules": rules, "subjects": subjects,
            "policies": policies}


def load_acl(path: str) -> dict:
    """Zenoh's ``access_control`` object from an ACL file: the asmc format (YAML/JSON) or Zenoh's own JSON5
    (``{access_control: {...}}`` or the bare object with ``rules``), which is passed through."""
    try:
        text = open(path, encoding="utf-8").read()
    except OSError as e:
        raise RouterConfigError(f"--acl {path}: cannot read it ({e.strerror or e})") from None
    data: Any = None
    try:
        import yaml

        data = yaml.safe_load(text)
    except Exception:
        data = None  # JSON5 with comments or trailing commas: Zenoh's parser below
    if not isinstance(data, dict) or "access_control" in data or "rules" in data:
        import zenoh

        try:
            wrapped = text if (isinstance(data, dict) and "access_control" in data) or \
                _json5_has_access_control(text) else "{access_control: " + text + "}"
            conf = zenoh.Config.from_json5(wrapped)
            zacl = json.loads(conf.get_json("access_control"))
        except Exception as e:
            raise RouterConfigError(f"--acl {path}: neither the asmc format nor Zenoh access_control JSON5: "
                                    f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        if not zacl.get("enabled"):
            raise RouterConfigError(f"--acl {path}: access_control.enabled is not true (the ACL would be off)")
        return zacl
    try:
        return translate_acl(data)
    except RouterConfigError as e:
        raise RouterConfigError(f"--acl {path}: {e}") from None


def _json5_has_access_control(text: str) -> bool:
    import re

    return re.search(r"""(^|[{,\s])["']?access_control["']?\s*:""", text) is not None


def check_users_file(path: str) -> str:
    """The absolute path of a ``user:password`` file (Zenoh's usrpwd dictionary_file), checked: Zenoh reads
    it as it stands, so no comments and no blank lines."""
    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except OSError as e:
        raise RouterConfigError(f"--users {path}: cannot read it ({e.strerror or e})") from None
    if not lines:
        raise RouterConfigError(f"--users {path}: no user:password line")
    for n, ln in enumerate(lines, 1):
        user, sep, pw = ln.partition(":")
        if not sep or not user.strip() or not pw or ln.lstrip().startswith("#"):
            raise RouterConfigError(f"--users {path}:{n}: expected user:password (one a line; Zenoh reads the "
                                    "file as it stands: no comments or blank lines)")
    return os.path.abspath(path)


# ---- the router config ----------------------------------------------------------------------------------

def router_zenoh_cfg(listen: Sequence[str] = (), *, connect: Sequence[str] = (), config: dict | None = None,
                     tls_cert: str = "", tls_key: str = "", tls_ca: str = "", mtls: bool = False,
                     users: str = "", acl: str = "") -> dict:
    """The ``zenoh:`` section (``bus.make_config`` input) of a router with these options."""
    if bool(tls_cert) != bool(tls_key):
        raise RouterConfigError("--tls-cert and --tls-key go together")
    if mtls and not (tls_cert and tls_ca):
        raise RouterConfigError("--mtls needs --tls-cert, --tls-key and --tls-ca (the CA of the clients)")
    if not listen:
        listen = DEFAULT_TLS_LISTEN if tls_cert else DEFAULT_LISTEN
    if any(str(e).startswith("tls/") for e in listen) and not tls_cert:
        raise RouterConfigError("a tls/ endpoint needs --tls-cert and --tls-key")
    extra: dict[str, Any] = {}
    if users:
        extra["transport/auth/usrpwd/dictionary_file"] = check_users_file(users)
    if acl:
        extra["access_control"] = load_acl(acl)
    extra.update(config or {})
    tls = {"root_ca": tls_ca, "cert": tls_cert, "key": tls_key, "mtls": mtls}
    try:
        bus.security_keys({"tls": tls})  # the file checks, with zenoh.tls's wording
    except ValueError as e:
        raise RouterConfigError(str(e).replace("zenoh.tls.root_ca", "--tls-ca").replace(
            "zenoh.tls.cert", "--tls-cert").replace("zenoh.tls.key", "--tls-key")) from None
    return {"mode": "router", "listen": list(listen), "connect": list(connect), "tls": tls, "config": extra}


def describe(zcfg: dict) -> str:
    tls = zcfg.get("tls") or {}
    extra = zcfg.get("config") or {}
    parts = []
    if tls.get("cert"):
        parts.append("mTLS" if tls.get("mtls") else "TLS")
    if "transport/auth/usrpwd/dictionary_file" in extra:
        parts.append("user/password")
    if "access_control" in extra:
        parts.append(f"ACL ({len(extra['access_control'].get('policies') or [])} policies, default "
                     f"{extra['access_control'].get('default_permission', 'deny')})")
    return ", ".join(parts) or "no authentication"


def run_router(listen: Sequence[str] = DEFAULT_LISTEN, config: dict | None = None, *,
               connect: Sequence[str] = (), stop: threading.Event | None = None,
               announce: Callable[[str], None] | None = None, zenoh_cfg: dict | None = None) -> int:
    """Serve as a Zenoh router on ``listen`` (``config``: extra Zenoh keys, passed through; or a whole
    ``zenoh_cfg`` from ``router_zenoh_cfg``) until ``stop`` is set or SIGINT/SIGTERM arrives (when called from
    the main thread). Returns 0."""
    announce = announce or (lambda line: print(line, file=sys.stderr, flush=True))
    stop = stop or threading.Event()
    zcfg = zenoh_cfg or {"mode": "router", "listen": list(listen), "connect": list(connect),
                         "config": dict(config or {})}
    listen, connect = zcfg["listen"], zcfg["connect"]
    session = bus.open_session(zcfg, "router")
    old: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: stop.set())
    try:
        announce(f"asmc-gcs router: zid {session.zid()} listening on {', '.join(listen) or '(nothing)'}"
                 + (f", connected to {', '.join(connect)}" if connect else "")
                 + f"; {describe(zcfg)}; Ctrl-C to stop")
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        session.close()
    announce("asmc-gcs router: stopped")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The router's options (shared by ``asmc-gcs router`` and ``python -m gcs.station.router``)."""
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN[0]}, or "
                        f"{DEFAULT_TLS_LISTEN[0]} with --tls-cert)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to connect to (repeatable)")
    p.add_argument("--tls-cert", default="", metavar="PEM", help="the router's TLS certificate (tls/ endpoints)")
    p.add_argument("--tls-key", default="", metavar="PEM", help="its private key")
    p.add_argument("--tls-ca", default="", metavar="PEM",
                   help="CA that signs client certificates (with --mtls) and other routers' certificates")
    p.add_argument("--mtls", action="store_true", help="require a client certificate signed by --tls-ca")
    p.add_argument("--users", default="", metavar="FILE",
                   help="require user/password authentication; FILE has one user:password a line")
    p.add_argument("--acl", default="", metavar="FILE",
                   help="access control: the asmc ACL format (YAML/JSON: vehicles, ground_stations; see the README) or "
                        "Zenoh's access_control JSON5")


def zenoh_cfg_from_args(args: argparse.Namespace) -> dict:
    return router_zenoh_cfg(args.listen, connect=args.connect, tls_cert=args.tls_cert, tls_key=args.tls_key,
                            tls_ca=args.tls_ca, mtls=args.mtls, users=args.users, acl=args.acl)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asmc-gcs router", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        zcfg = zenoh_cfg_from_args(args)
    except RouterConfigError as e:
        print(f"asmc-gcs router: {e}", file=sys.stderr)
        return 2
    return run_router(zenoh_cfg=zcfg)


if __name__ == "__main__":
    sys.exit(main())
