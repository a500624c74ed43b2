"""Signed commands: the envelope every command travels in when the station has a secret.

The MQTT payload on ``gcs/<station>/cmd`` is a JSON object::

    {"command": "<the command JSON, as a string>", "ts": <ms since the epoch>,
     "nonce": "<16-64 hex digits>", "sig": "<hex HMAC-SHA256>"}

``sig = HMAC-SHA256(secret_utf8, f"{ts}\\n{nonce}\\n".encode() + command.encode("utf-8"))``;
the command string is the command JSON of docs/bus.md (no ``token`` field). The station
refuses a ``ts`` more than ``WINDOW_MS`` from its wall clock, a nonce it has seen within that
window, and a bad signature. The secret itself never travels. ``sign`` is used by every sender
(``gcs send``, the terminal client, consoles), ``verify`` by the station; both are pure.

The station's retained documents (``status``, ``mission``) are sealed with the same secret:
``seal`` adds ``signed_at`` (ms) and ``sig = HMAC-SHA256(secret, topic + "\\n" + canonical JSON
of the document without sig)`` (canonical: keys sorted, no spaces). The topic is signed, so a
document cannot be moved to another station's topic; ``check_seal`` tells a reader whether the
station wrote it. Sealing proves who wrote a document, not that it is current: a reader sees
``signed_at`` and judges its age.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
import secrets
import time
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

WINDOW_MS = 30_000  # a command's ts may be this far from the station's clock, either way
MAX_NONCES = 20_000  # nonces remembered at once (bounded memory); beyond: refused, not dropped
ENVELOPE_KEYS = frozenset({"command", "ts", "nonce", "sig"})
_NONCE = re.compile(r"[0-9a-fA-F]{16,64}")
_SIG = re.compile(r"[0-9a-fA-F]{64}")
MIN_SECRET_BYTES = 16


class AuthRefused(ValueError):
    """A command envelope that is not accepted; ``verified`` says whether the signature held
    (only then may the station answer the sender)."""

    def __init__(self, reason: str, verified: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.verified = verified


def now_ms() -> int:
    return int(time.time() * 1000)


def _key(secret: str | bytes) -> bytes:
    return secret.encode("utf-8") if isinstance(secret, str) else bytes(secret)


def signature(secret: str | bytes, command: str, ts: int, nonce: str) -> str:
    """The hex HMAC-SHA256 of the envelope fields (see the module docstring)."""
    message = f"{ts}\n{nonce}\n".encode() + command.encode("utf-8")
    return hmac.new(_key(secret), message, hashlib.sha256).hexdigest()


def sign(
    secret: str | bytes, command_str: str, ts: int | None = None, nonce: str | None = None
) -> dict[str, Any]:
    """The envelope of ``command_str`` (now, with a fresh random nonce unless given)."""
    ts = now_ms() if ts is None else int(ts)
    nonce = secrets.token_hex(16) if nonce is None else nonce
    return {
        "command": command_str,
        "ts": ts,
        "nonce": nonce,
        "sig": signature(secret, command_str, ts, nonce),
    }


def is_envelope(doc: Any) -> bool:
    """Whether a decoded payload is meant as an envelope (has a ``sig`` or a ``command``)."""
    return isinstance(doc, dict) and ("sig" in doc or "command" in doc)


class NonceCache:
    """Nonces seen within the window, oldest first; memory is bounded by ``max_entries``."""

    def __init__(self, window_ms: int = WINDOW_MS, max_entries: int = MAX_NONCES) -> None:
        self.window_ms = window_ms
        self.max_entries = max_entries
        self._seen: OrderedDict[str, int] = OrderedDict()  # nonce -> wall time it was taken

    def __len__(self) -> int:
        return len(self._seen)

    def _expire(self, now: int) -> None:
        # a nonce must be kept as long as a command carrying it could still be in the window:
        # its ts may be up to window_ms ahead of the clock, so keep it 2 windows after arrival
        horizon = now - 2 * self.window_ms
        while self._seen:
            nonce, at = next(iter(self._seen.items()))
            if at >= horizon:
                break
            del self._seen[nonce]

    def take(self, nonce: str, now: int) -> str | None:
        """Record ``nonce``; the refusal when it was seen already or the cache is full."""
        self._expire(now)
        if nonce in self._seen:
            return "replayed command: its nonce was already used"
        if len(self._seen) >= self.max_entries:
            return (
                f"too many commands: more than {self.max_entries} within "
                f"{2 * self.window_ms // 1000} s"
            )
        self._seen[nonce] = now
        return None


def verify(
    secret: str | bytes,
    envelope: Mapping[str, Any],
    *,
    nonces: NonceCache | None = None,
    now: int | None = None,
    window_ms: int = WINDOW_MS,
) -> str:
    """The command string of a valid envelope; AuthRefused (one sentence) otherwise.

    The signature is checked before the time and the nonce, so that nobody without the secret
    can fill the nonce cache; ``AuthRefused.verified`` is True for refusals after it held.
    """
    if not isinstance(envelope, Mapping):
        raise AuthRefused("signed command must be a JSON object")
    missing = sorted(ENVELOPE_KEYS - set(envelope))
    if missing:
        raise AuthRefused(f"unauthorised: the command envelope has no {missing[0]!r}")
    extra = sorted(set(envelope) - ENVELOPE_KEYS)
    if extra:
        raise AuthRefused(f"the command envelope does not take field {str(extra[0])[:40]!r}")
    command, ts, nonce, sig = (envelope[k] for k in ("command", "ts", "nonce", "sig"))
    if not isinstance(command, str):
        raise AuthRefused("the envelope's command must be a string (the command JSON)")
    if isinstance(ts, bool) or not isinstance(ts, int) or not 0 <= ts < 10**15:
        raise AuthRefused("the envelope's ts must be whole milliseconds since the epoch")
    if not isinstance(nonce, str) or not _NONCE.fullmatch(nonce):
        raise AuthRefused("the envelope's nonce must be 16 to 64 hex digits")
    if not isinstance(sig, str) or not _SIG.fullmatch(sig):
        raise AuthRefused("unauthorised: the envelope's sig must be 64 hex digits")
    try:
        expected = signature(secret, command, ts, nonce)
    except UnicodeEncodeError:  # lone surrogates from JSON escapes
        raise AuthRefused("the envelope's command is not encodable as UTF-8") from None
    if not hmac.compare_digest(expected.encode("ascii"), sig.lower().encode("ascii")):
        raise AuthRefused("unauthorised: bad signature")
    now = now_ms() if now is None else now
    if abs(ts - now) > window_ms:
        raise AuthRefused(
            f"stale command: its ts is {(ts - now) / 1000:+.1f} s from the station's clock "
            f"(at most {window_ms / 1000:g} s)",
            verified=True,
        )
    if nonces is not None:
        reason = nonces.take(nonce, now)
        if reason is not None:
            raise AuthRefused(reason, verified=True)
    return command


def check_secret(secret: str, key: str) -> str:
    """A usable command secret (ValueError naming ``key`` otherwise)."""
    if len(secret.encode("utf-8")) < MIN_SECRET_BYTES:
        raise ValueError(f"{key} must be at least {MIN_SECRET_BYTES} bytes long")
    return secret


# --- sealed retained documents ----------------------------------------------------------------


def _canonical(doc: Mapping[str, Any]) -> bytes:
    body = {k: v for k, v in doc.items() if k != "sig"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return text.encode("utf-8")


def _seal_sig(secret: str | bytes, topic: str, doc: Mapping[str, Any]) -> str:
    message = topic.encode("utf-8") + b"\n" + _canonical(doc)
    return hmac.new(_key(secret), message, hashlib.sha256).hexdigest()


def seal(
    secret: str | bytes, topic: str, doc: Mapping[str, Any], at: int | None = None
) -> dict[str, Any]:
    """``doc`` with ``signed_at`` (ms since the epoch; now unless given) and its ``sig``."""
    out = {k: v for k, v in doc.items() if k not in ("sig", "signed_at")}
    out["signed_at"] = now_ms() if at is None else int(at)
    out["sig"] = _seal_sig(secret, topic, out)
    return out


def check_seal(secret: str | bytes, topic: str, doc: Any) -> str | None:
    """None when the station holding ``secret`` wrote ``doc`` for ``topic``; else why not."""
    if not isinstance(doc, Mapping):
        return "not a JSON object"
    sig = doc.get("sig")
    if sig is None:
        return "not signed"
    if not isinstance(sig, str) or not _SIG.fullmatch(sig):
        return "its sig is not 64 hex digits"
    try:
        expected = _seal_sig(secret, topic, doc)
    except (TypeError, ValueError):  # not JSON-able (NaN), lone surrogates
        return "its content cannot be checked"
    if not hmac.compare_digest(expected.encode("ascii"), sig.lower().encode("ascii")):
        return "bad signature (not written by a station with this secret, or altered)"
    return None
