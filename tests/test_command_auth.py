"""Signed commands and the command parser: every malformed input is a refusal with a reason.

The HMAC is recomputed here from its definition (docs/bus.md) with hashlib, not taken from
``gcs.station.auth``; the parser is fuzzed with hypothesis (seeded, derandomized).
"""

from __future__ import annotations

import hashlib
import hmac
import json
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.station import auth
from gcs.station.remote import MAX_PAYLOAD, Command, CommandRefused, parse_command

SECRET = "correct-horse-battery-staple"
PREFIX = "gcs/a/reply"
NOW = 1_800_000_000_000  # ms


def reference_sig(secret: str, command: str, ts: int, nonce: str) -> str:
    message = str(ts).encode() + b"\n" + nonce.encode() + b"\n" + command.encode("utf-8")
    return hmac.new(secret.encode("utf-8"), message, hashlib.sha256).hexdigest()


def test_the_envelope_is_the_documented_hmac() -> None:
    command = json.dumps({"id": "c-1", "cmd": "land", "note": "héllo"})
    env = auth.sign(SECRET, command, ts=NOW, nonce="00112233445566778899aabbccddeeff")
    assert set(env) == {"command", "ts", "nonce", "sig"}
    assert env["command"] == command and env["ts"] == NOW
    assert env["sig"] == reference_sig(SECRET, command, NOW, "00112233445566778899aabbccddeeff")
    assert SECRET not in json.dumps(env)  # the secret never travels
    fresh = [auth.sign(SECRET, command) for _ in range(3)]
    assert len({e["nonce"] for e in fresh}) == 3  # a new nonce every time
    assert all(len(e["nonce"]) == 32 for e in fresh)


def test_verify_accepts_once_and_refuses_replays_stale_and_forged() -> None:
    nonces = auth.NonceCache()
    command = '{"id":"x","cmd":"land"}'
    env = auth.sign(SECRET, command, ts=NOW, nonce="ab" * 8)
    assert auth.verify(SECRET, env, nonces=nonces, now=NOW + 29_000) == command
    with pytest.raises(auth.AuthRefused, match="replayed") as replay:
        auth.verify(SECRET, env, nonces=nonces, now=NOW + 29_500)
    assert replay.value.verified
    for skew in (-30_001, 30_001):
        stale = auth.sign(SECRET, command, ts=NOW + skew)
        with pytest.raises(auth.AuthRefused, match="stale command") as err:
            auth.verify(SECRET, stale, nonces=nonces, now=NOW)
        assert err.value.verified
    cases: list[tuple[dict[str, Any], str]] = [
        ({**env, "sig": reference_sig("other-secret-0123456", command, NOW, "ab" * 8)}, "bad sig"),
        ({**env, "command": command.replace("land", "estop")}, "bad signature"),
        ({**env, "ts": NOW + 1}, "bad signature"),
        ({**env, "sig": "é" * 64}, "64 hex digits"),  # non-ASCII: no TypeError
        ({**env, "sig": 5}, "64 hex digits"),
        ({**env, "nonce": "xyz"}, "16 to 64 hex digits"),
        ({**env, "nonce": "a" * 65}, "16 to 64 hex digits"),
        ({**env, "ts": "now"}, "whole milliseconds"),
        ({**env, "ts": True}, "whole milliseconds"),
        ({**env, "ts": 10**400}, "whole milliseconds"),
        ({**env, "command": {"id": "x"}}, "must be a string"),
        ({**env, "extra": 1}, "does not take field 'extra'"),
        ({k: v for k, v in env.items() if k != "sig"}, "has no 'sig'"),
        ({**env, "command": "\ud800"}, "bad signature|not encodable"),
    ]
    for bad, needle in cases:
        with pytest.raises(auth.AuthRefused) as err:
            auth.verify(SECRET, bad, nonces=auth.NonceCache(), now=NOW)
        assert not err.value.verified, bad
        assert any(n in err.value.reason for n in needle.split("|")), (needle, err.value.reason)
        assert SECRET not in err.value.reason


def test_nonce_memory_is_bounded_and_expires() -> None:
    cache = auth.NonceCache(window_ms=1000, max_entries=3)
    for k in range(3):
        assert cache.take(f"{k:016x}", now=k) is None
    assert "too many commands" in (cache.take("f" * 16, now=10) or "")
    assert len(cache) == 3
    assert cache.take("f" * 16, now=2_003) is None  # the first ones expired after 2 windows
    assert len(cache) == 1
    assert cache.take("f" * 16, now=2_004) is not None  # still remembered


# --- the command parser: one test per class of malformed input ----------------------------


@pytest.mark.parametrize(
    ("payload", "needle"),
    [
        (b"\xff\xfe", "not valid UTF-8"),
        (b"{not json", "not valid JSON"),
        (b"[" * 100_000 + b"]" * 100_000, "nests JSON deeper"),
        (b'{"id": "a", "cmd": "land", "x": ' + b"[" * 40 + b"]" * 40 + b"}", "nests JSON deeper"),
        (b"[1, 2]", "must be a JSON object, got list"),
        (b'"land"', "must be a JSON object, got str"),
        (b"null", "must be a JSON object, got NoneType"),
        (b'{"id": "a", "cmd": "land", "n": 1e999}', "too large"),
        (b'{"id": "a", "cmd": "land", "n": NaN}', "not a number JSON allows"),
        (b'{"id": "a", "cmd": "land", "n": ' + b"9" * 5000 + b"}", "not valid JSON"),
        (b'{"id": 5, "cmd": "land"}', "non-empty string 'id'"),
        (b'{"id": "' + b"i" * 201 + b'", "cmd": "land"}', "at most 200 characters"),
        (b'{"id": "a", "cmd": ["land"]}', "unknown command ['land']"),
        (b'{"id": "a", "cmd": "remove", "uav": 7}', "remove.uav must be a UAV id"),
        (b'{"id": "a", "cmd": "estop", "uav": ""}', "estop.uav must be a UAV id"),
        (b'{"id": "a", "cmd": "start", "mission": 3}', "start.mission must be a mission name"),
        (b'{"id": "a", "cmd": "start", "document": 3}', "start.document must be"),
        (b'{"id": "a", "cmd": "land", "reply_to": "gcs/a/reply/#"}', "reply_to must be"),
        (b'{"id": "a", "cmd": "land", "reply_to": "gcs/b/reply/x"}', "reply_to must be"),
        (b'{"id": "a", "cmd": "land", "reply_to": 5}', "reply_to must be"),
        (b'{"id": "a", "cmd": "land", "token": "t\xc3\xa9"}', "carry no 'token'"),
        (b'{"id": "a", "cmd": "land", "\xc3\xa9": 1}', "does not take field '\u00e9'"),
        (b" " * (MAX_PAYLOAD + 1), "the limit is"),
    ],
)
def test_malformed_commands_are_refused_with_a_reason(payload: bytes, needle: str) -> None:
    with pytest.raises(CommandRefused) as err:
        parse_command(payload, reply_prefix=PREFIX)
    assert needle in err.value.reason
    assert "\n" not in err.value.reason and len(err.value.reason) < 300


def test_a_good_command_parses() -> None:
    cmd = parse_command(
        b'{"id": "c", "cmd": "estop", "uav": "cf3", "reply_to": "gcs/a/reply/me"}',
        reply_prefix=PREFIX,
    )
    assert cmd == Command("c", "estop", {"uav": "cf3"}, "gcs/a/reply/me")


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(
            st.sampled_from(["id", "cmd", "uav", "mission", "document", "reply_to", "token", "x"])
            | st.text(max_size=5),
            children,
            max_size=5,
        )
    ),
    max_leaves=20,
)
commands_like = st.fixed_dictionaries(
    {"id": st.text(max_size=8) | st.integers(), "cmd": st.sampled_from(["land", "start", "x"])},
    optional={
        "uav": json_values,
        "mission": json_values,
        "document": json_values,
        "reply_to": st.sampled_from(["gcs/a/reply/x", "gcs/a/reply/+", "x"]) | json_values,
    },
)
FUZZ_CASES = 3000


@settings(
    max_examples=FUZZ_CASES,
    derandomize=True,  # seeded: the same cases every run
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    st.one_of(
        st.binary(max_size=300),
        json_values.map(lambda v: json.dumps(v).encode()),
        commands_like.map(lambda v: json.dumps(v).encode()),
        commands_like.map(lambda v: json.dumps(v, ensure_ascii=False).encode("utf-8", "replace")),
        st.text(max_size=200).map(lambda t: t.encode("utf-8", "surrogatepass")),
    )
)
def test_fuzzed_payloads_only_ever_parse_or_are_refused(payload: bytes) -> None:
    try:
        result = parse_command(payload, reply_prefix=PREFIX)
    except CommandRefused as exc:
        assert exc.reason and "\n" not in exc.reason
    else:
        assert isinstance(result, Command)


@settings(max_examples=500, derandomize=True, deadline=None)
@given(json_values, st.text(max_size=70), st.integers(), st.text(max_size=70) | st.integers())
def test_fuzzed_envelopes_are_refused_without_the_secret(
    command: Any, nonce: str, ts: int, sig: Any
) -> None:
    envelope = {"command": command, "ts": ts, "nonce": nonce, "sig": sig}
    with pytest.raises(auth.AuthRefused) as err:
        auth.verify(SECRET, envelope, nonces=auth.NonceCache(), now=NOW)
    assert not err.value.verified


# --- sealed retained documents ----------------------------------------------------------------


def reference_seal(secret: str, topic: str, doc: dict[str, Any]) -> str:
    body = {k: v for k, v in doc.items() if k != "sig"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    message = topic.encode() + b"\n" + text.encode("utf-8")
    return hmac.new(secret.encode("utf-8"), message, hashlib.sha256).hexdigest()


def test_a_sealed_status_is_the_documented_hmac_over_topic_and_document() -> None:
    doc = {"state": "online", "commands": "signed", "uavs": ["cf1", "cf2"], "name": "hé"}
    sealed = auth.seal(SECRET, "gcs/a/status", doc, at=NOW)
    assert sealed["signed_at"] == NOW and {k: sealed[k] for k in doc} == doc
    assert sealed["sig"] == reference_seal(SECRET, "gcs/a/status", sealed)
    assert SECRET not in json.dumps(sealed)
    # what a reader gets back from the broker: the JSON text, keys in any order
    wire = json.loads(json.dumps(dict(reversed(list(sealed.items())))))
    assert auth.check_seal(SECRET, "gcs/a/status", wire) is None
    # re-sealing replaces the old seal instead of signing it
    again = auth.seal(SECRET, "gcs/a/status", sealed, at=NOW + 5)
    assert again["signed_at"] == NOW + 5 and auth.check_seal(SECRET, "gcs/a/status", again) is None


def test_a_forged_altered_or_moved_status_does_not_verify() -> None:
    sealed = auth.seal(SECRET, "gcs/a/status", {"state": "offline"}, at=NOW)
    assert auth.check_seal(SECRET, "gcs/a/status", {"state": "online"}) == "not signed"
    altered = {**sealed, "state": "online"}
    assert "bad signature" in str(auth.check_seal(SECRET, "gcs/a/status", altered))
    # the same document on another station's topic (stations sharing a secret)
    assert "bad signature" in str(auth.check_seal(SECRET, "gcs/b/status", sealed))
    # the mission topic's seal does not stand for the status
    assert "bad signature" in str(auth.check_seal(SECRET, "gcs/a/mission", sealed))
    forged = auth.seal("another-secret-of-16-bytes", "gcs/a/status", {"state": "online"})
    assert "bad signature" in str(auth.check_seal(SECRET, "gcs/a/status", forged))
    assert auth.check_seal(SECRET, "gcs/a/status", {**sealed, "sig": "zz"}) is not None
    assert auth.check_seal(SECRET, "gcs/a/status", ["state"]) == "not a JSON object"
