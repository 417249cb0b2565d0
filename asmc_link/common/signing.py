"""MAVLink 2 message signing for the GCS link (asmc_link/gcs_link.py) and the bridge (asmc_link/bridge.py).

The key (never in the repository, never in a run's config.yaml):
- ``links.signing_key_file``: a file holding 64 hex digits (the 32-byte key itself), or else one line of
  passphrase whose SHA-256 is the key (MAVProxy's ``signing setup <passphrase>`` convention);
- else the environment variable named by ``links.signing_key_env`` (default ``ASMC_SIGNING_KEY``), same two
  forms. The file wins when both are set: it is explicit configuration (and named in config.yaml), the
  environment is ambient. Both empty or unset: no signing.
A missing, unreadable, empty, multi-line, non-text or all-zero key is a ``ConfigError`` (one line, exit 2);
the message names the key's source, never its contents.

With a key (``Signing``): every frame out is signed, link id 0, the timestamp from the wall clock (10 us
since 2015-01-01, ``refresh()`` before each send keeps it there, as the spec asks; pymavlink alone only adds
1 per frame). Frames in must carry a good signature with a timestamp newer than the last one of their stream
(link id, sysid, compid), and a new stream may be at most one minute behind our clock; everything else is
dropped (pymavlink returns it as BAD_DATA, so it is also in the link's bad-frame count) unless its message is
in ``links.signing_unsigned``. Rejections are counted by cause in ``SigningStats``: unsigned, bad signature
(wrong key or altered frame), replay (timestamp not newer than the stream's last) and too old (a new stream
more than a minute behind).

The signature check is pymavlink's ``MAVLink.check_signature`` with one change: pymavlink 2.4.50 records a
frame's timestamp as the stream's latest *before* it compares the signature, so one forged frame with a far
future timestamp and any signature would make every later genuine frame of that stream look like a replay.
Here the signature is checked first (as the C library does) and only a good frame moves the stream on.

Replay protection lives in memory: after a restart, a frame captured less than a minute before it is
accepted once on a stream not seen since (the spec's window; persisting the timestamp would close it).
"""

from __future__ import annotations

import difflib
import hashlib
import hmac
import os
import re
import struct
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from asmc_link.common.config import ConfigError
from asmc_link.common.mavio import mavlink

EPOCH_2015_S = 1420070400  # MAVLink signing timestamps count 10 us units from 2015-01-01 00:00 UTC
NEW_STREAM_WINDOW = 6000 * 1000  # 60 s in 10 us units: how far behind our clock a new stream may start
KEY_SOURCE = "signing key"

# Messages that change the vehicle: links.signing_unsigned may never name them (nor any SET_*), or signing
# would protect nothing.
NEVER_UNSIGNED = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "COMMAND_CANCEL", "PARAM_SET", "PARAM_EXT_SET", "PARAM_MAP_RC",
    "SETUP_SIGNING", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "FILE_TRANSFER_PROTOCOL", "MISSION_ITEM",
    "MISSION_ITEM_INT", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
    "MISSION_WRITE_PARTIAL_LIST", "HIL_ACTUATOR_CONTROLS",
})


def message_names() -> frozenset[str]:
    """Every message name of the dialect the links speak (pymavlink's common)."""
    return frozenset(cls.msgname for cls in mavlink.mavlink_map.values())


def unsigned_list_problem(names: Iterable[Any]) -> str | None:
    """Why ``links.signing_unsigned`` cannot be this list, or None if it can."""
    known = message_names()
    for n in names:
        if not isinstance(n, str) or n not in known:
            close = difflib.get_close_matches(str(n), sorted(known), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            return f"expected MAVLink message names (pymavlink common): {n!r} is not one{hint}"
        if n in NEVER_UNSIGNED or n.startswith("SET_"):
            return (f"{n} changes the vehicle and must always be signed: remove it (only telemetry-like "
                    "messages such as RADIO_STATUS or HEARTBEAT may pass unsigned)")
    return None


def parse_key(data: bytes, source: str, path: str, where: Any) -> bytes:
    """The 32-byte key of one key text: 64 hex digits, or a one-line passphrase (its SHA-256)."""

    def bad(why: str) -> ConfigError:
        return ConfigError(source, path, why, where)

    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise bad("expected text (64 hex digits or a passphrase), got binary data") from None
    if not text:
        raise bad("empty: expected 64 hex digits or a passphrase")
    if "\n" in text or "\r" in text:
        raise bad("expected one line (64 hex digits or a passphrase), got several")
    if len(text) == 64 and re.fullmatch(r"[0-9A-Fa-f]{64}", text):
        key = bytes.fromhex(text)
    else:
        key = hashlib.sha256(text.encode("utf-8")).digest()
    if not any(key):
        raise bad("an all-zero key means 'signing off' in MAVLink: use another key")
    return key


def load_key_file(path: str) -> bytes:
    try:
        with open(path, "rb") as f:
            data = f.read(4097)
    except OSError as e:
        raise ConfigError(KEY_SOURCE, "links.signing_key_file", f"cannot read: {e.strerror or e}", path) from None
    if len(data) > 4096:
        raise ConfigError(KEY_SOURCE, "links.signing_key_file",
                          "expected 64 hex digits or a one-line passphrase, got a large file", path)
    return parse_key(data, KEY_SOURCE, "links.signing_key_file", path)


def key_from_config(cfg: Mapping[str, Any], environ: Mapping[str, str] | None = None) -> bytes | None:
    """The signing key the configuration asks for (file first, then environment), None = signing off.
    Raises ``ConfigError``."""
    links = cfg["links"]
    path = links.get("signing_key_file") or ""
    if path:
        return load_key_file(str(path))
    var = links.get("signing_key_env") or ""
    if not var:
        return None
    value = (os.environ if environ is None else environ).get(var, "")
    if not value:
        return None
    return parse_key(value.encode("utf-8", "surrogateescape"), f"environment variable {var}",
                     "links.signing_key_env", var)


def wall_timestamp(now: float | None = None) -> int:
    """The signing timestamp of this wall-clock instant (10 us units since 2015-01-01)."""
    t = time.time() if now is None else now
    return max(0, int((t - EPOCH_2015_S) * 100_000))


@dataclass
class SigningStats:
    """What signing let in and kept out on one MAVLink object (counters, never reset)."""

    signed_ok: int = 0  # frames with a good signature
    unsigned_allowed: int = 0  # frames of links.signing_unsigned that came unsigned (or badly signed)
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0  # wrong key, or the frame was altered
    rejected_replay: int = 0  # timestamp not newer than the stream's last: a replayed (or reordered) frame
    rejected_too_old: int = 0  # a new stream starting more than a minute behind our clock

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay + self.rejected_too_old

    def as_dict(self, prefix: str = "") -> dict[str, int]:
        d = {f"{prefix}{f.name}": getattr(self, f.name) for f in fields(self)}
        d[f"{prefix}rejected"] = self.rejected
        return d


class Signing:
    """Signing set up on one pymavlink ``MAVLink`` object (see the module docstring)."""

    def __init__(self, mav: mavlink.MAVLink, key: bytes, unsigned: Iterable[str] = (),
                 sign_outgoing: bool = True, link_id: int = 0) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.mav = mav
        self.key = bytes(key)
        self.allowed = frozenset(int(getattr(mavlink, f"MAVLINK_MSG_ID_{n}")) for n in unsigned)
        self.stats = SigningStats()
        self._why: str | None = None
        s = mav.signing
        s.secret_key = self.key
        s.link_id = link_id
        s.sign_outgoing = sign_outgoing
        s.timestamp = wall_timestamp()
        s.allow_unsigned_callback = self._accept_unsigned
        mav.check_signature = self._check_signature  # shadows pymavlink's method on this object only

    @classmethod
    def from_config(cls, mav: mavlink.MAVLink, cfg: Mapping[str, Any], sign_outgoing: bool = True,
                    key: bytes | None = None) -> Signing | None:
        """Signing as configured on ``mav``, or None when no key is configured. Raises ``ConfigError``."""
        if key is None:
            key = key_from_config(cfg)
        if key is None:
            return None
        return cls(mav, key, cfg["links"].get("signing_unsigned", ()), sign_outgoing=sign_outgoing)

    def refresh(self) -> None:
        """Move the outgoing timestamp up to the wall clock (it never goes back)."""
        s = self.mav.signing
        now = wall_timestamp()
        if now > s.timestamp:
            s.timestamp = now

    # pymavlink calls these two from MAVLink.decode
    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        s = self.mav.signing
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        ts = tlow + (thigh << 32)
        sig = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(sig, bytes(msgbuf[-6:])):
            self._why = "bad_signature"
            return False
        stream = (link_id, src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if last is not None:
            if ts <= last:
                self._why = "replay"
                return False
        else:
            self.refresh()
            if ts + NEW_STREAM_WINDOW < s.timestamp:
                self._why = "too_old"
                return False
        s.stream_timestamps[stream] = ts
        if ts > s.timestamp:
            s.timestamp = ts
        self.stats.signed_ok += 1
        return True

    def _accept_unsigned(self, mav: Any, msg_id: int) -> bool:  # noqa: ARG002
        why, self._why = self._why, None
        if msg_id in self.allowed:
            self.stats.unsigned_allowed += 1
            return True
        st = self.stats
        if why is None:
            st.rejected_unsigned += 1
        elif why == "bad_signature":
            st.rejected_bad_signature += 1
        elif why == "replay":
            st.rejected_replay += 1
        else:
            st.rejected_too_old += 1
        return False
