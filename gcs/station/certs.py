"""`asmc-gcs certs DIR`: a small certificate authority for a locked-down asmc bus (TLS, mTLS, ACL by name).

Writes, in DIR (created; existing files are kept unless ``--force``)::

    ca.pem, ca.key                  the CA (self-signed; keep ca.key off the vehicles)
    router.pem, router.key          the router's server certificate: localhost, 127.0.0.1 (+ --host ...)
    <name>.pem, <name>.key          one client certificate per --client NAME, common name NAME

Client certificates carry both TLS client and server usage and the same host names as the router, so a peer
may listen with its own. The common name is what a router's ACL matches (``cert_common_names``): name a
vehicle's certificate after the vehicle (``mambo1``), a ground station's after its role (``gcs-ro``).

Keys are EC P-256, written 0600. Needs the ``cryptography`` package (``pip install 'asmc-link[secure]'``).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

DEFAULT_HOSTS = ("localhost", "127.0.0.1")
DEFAULT_CLIENTS = ("mambo1", "mambo2", "gcs", "gcs-ro")
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


class CertsError(Exception):
    """A one-line reason (missing package, bad name, file exists)."""


def _crypto():
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError:
        raise CertsError("the 'cryptography' package is missing: pip install cryptography "
                         "(or pip install 'asmc-link[secure]')") from None
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


def _san(x509, hosts: Iterable[str]):
    names = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def _write(path: Path, data: bytes, private: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def make_certs(directory: str | os.PathLike, clients: Sequence[str] = DEFAULT_CLIENTS, *,
               hosts: Sequence[str] = DEFAULT_HOSTS, days: int = 365, force: bool = False) -> dict[str, str]:
    """Write the CA, the router certificate and one client certificate per name; return {name: path}
    (``ca``, ``ca_key``, ``router``, ``router_key``, ``<client>``, ``<client>_key``)."""
    x509, hashes, serialization, ec, EKU, NameOID = _crypto()
    for name in clients:
        if not _NAME.fullmatch(name) or name in ("ca", "router"):
            raise CertsError(f"bad client name {name!r}: expected letters, digits, '_', '-', '.' "
                             "(and not 'ca' or 'router')")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    files = ["ca", "router", *clients]
    if not force:
        clash = [str(out / f"{n}.pem") for n in files if (out / f"{n}.pem").exists()]
        if clash:
            raise CertsError(f"{clash[0]} exists (use --force to overwrite)")
    now = _dt.datetime.now(_dt.timezone.utc) - _dt.timedelta(minutes=5)
    until = now + _dt.timedelta(days=days)
    pem = serialization.Encoding.PEM

    def key_bytes(key) -> bytes:
        return key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "asmc-link CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False),
                         critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    written: dict[str, str] = {}
    _write(out / "ca.pem", ca.public_bytes(pem), False)
    _write(out / "ca.key", key_bytes(ca_key), True)
    written["ca"], written["ca_key"] = str(out / "ca.pem"), str(out / "ca.key")

    def leaf(cn: str, usages) -> None:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
                .issuer_name(ca_name).public_key(key.public_key())
                .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, key_encipherment=False, key_cert_sign=False,
                                             content_commitment=False, data_encipherment=False,
                                             key_agreement=False, crl_sign=False, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
                .add_extension(_san(x509, hosts), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write(out / f"{cn}.pem", cert.public_bytes(pem), False)
        _write(out / f"{cn}.key", key_bytes(key), True)
        written[cn], written[f"{cn}_key"] = str(out / f"{cn}.pem"), str(out / f"{cn}.key")

    both = [EKU.SERVER_AUTH, EKU.CLIENT_AUTH]
    leaf("router", both)  # a router also connects to other routers
    for name in clients:
        leaf(name, both)
    return written
