"""Station configuration (``gcs serve --config gcs.toml``).

A TOML file names the station, its fleets (link URIs flown together as one swarm), the MQTT
broker (optional), the control rate, the safety distance, the arena (the station's geofence:
every mission must fit inside it), where flight logs go and which mission files may be run.
Every problem is reported as one sentence naming the key; nothing flies on a bad config.
See ``examples/gcs.toml`` for a commented example.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from gcs.links.registry import check_uri, link_class
from gcs.model.mission import Arena  # the station's geofence has the mission arena's form
from gcs.station.auth import check_secret


class ConfigError(ValueError):
    """A configuration problem, phrased as one sentence naming the key."""


KEEP_LOGS = 1000  # flight logs a station keeps by default (months of missions, a few GB)
STATE_BUDGET = 250  # per-UAV state messages/s: 25 UAVs at 10 Hz (the swarm topic has all)


@dataclass(frozen=True, slots=True)
class FleetConfig:
    uri: str
    ids: tuple[str, ...] = ()
    telemetry_hz: float = 20.0
    lost_after: float = 1.0
    connect_timeout: float = 10.0
    options: Mapping[str, Any] = field(default_factory=dict)  # adapter-specific extras
    starts: tuple[tuple[float, float, float], ...] | None = None  # sim:// only: ENU pads


@dataclass(frozen=True, slots=True)
class TLSConfig:
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    insecure: bool = False


@dataclass(frozen=True, slots=True)
class MqttConfig:
    host: str
    port: int = 1883
    username: str | None = None
    password: str | None = field(default=None, repr=False)
    tls: TLSConfig | None = None
    state_rate: float = 10.0
    state_budget: int = STATE_BUDGET  # per-UAV state messages per second in all (0: none)
    keepalive: int = 10
    # when set, every command must come in an envelope signed with it (gcs.station.auth)
    command_secret: str | None = field(default=None, repr=False)
    insecure: bool = False  # take moving commands without broker credentials and secret


@dataclass(frozen=True, slots=True)
class WebConfig:
    """The web console (``[web]``): where it listens; loopback unless told otherwise."""

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = 8080

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"


@dataclass(frozen=True, slots=True)
class StationConfig:
    name: str = "gcs"
    fleets: tuple[FleetConfig, ...] = ()
    mqtt: MqttConfig | None = None
    control_rate: float = 50.0
    safety_distance: float = 0.3
    arena: Arena = field(default_factory=Arena)
    log_dir: Path = Path("logs")
    keep_logs: int = KEEP_LOGS  # newest flight logs kept in log_dir (0: all)
    log_every: int = 1  # flight logs keep every N-th control tick
    log_gzip: bool = False  # flight logs written compressed (.jsonl.gz)
    mission_dir: Path = Path("missions")
    speed: str = "realtime"  # clock: realtime, max (simulated), or a factor
    seed: int = 0
    web: WebConfig = field(default_factory=WebConfig)
    # who may send commands that move vehicles, over the bus or the web console
    command_secret: str | None = field(default=None, repr=False)
    insecure: bool = False

    @property
    def uav_ids(self) -> tuple[str, ...]:
        return tuple(uid for fleet in self.fleets for uid in fleet.ids)


# --- parsing helpers -------------------------------------------------------------------------


def _take(table: Mapping[str, Any], where: str, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"{where}.{unknown[0]} is not a known key (known: {', '.join(sorted(allowed))})"
        )
    return dict(table)


def _number(value: Any, key: str, *, positive: bool = False, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} must be a number, got {value!r}")
    number = float(value)
    if number != number or number in (float("inf"), float("-inf")):
        raise ConfigError(f"{key} must be finite, got {value!r}")
    if positive and number <= 0:
        raise ConfigError(f"{key} must be positive, got {value!r}")
    if minimum is not None and number < minimum:
        raise ConfigError(f"{key} must be at least {minimum}, got {value!r}")
    return number


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{key} must be a non-empty string, got {value!r}")
    return value


def _topic_level(value: Any, key: str) -> str:
    """A string usable as one MQTT topic level: no ``+ # /``, no NUL, not empty, short."""
    text = _string(value, key)
    bad = [c for c in text if c in "+#/\0" or not c.isprintable()]
    if bad:
        raise ConfigError(
            f"{key} must be one MQTT topic level (no +, #, / or control characters), got {text!r}"
        )
    if len(text.encode("utf-8")) > 100:
        raise ConfigError(f"{key} must be at most 100 bytes long, got {len(text)} characters")
    return text


def _fleet(raw: Any, index: int) -> FleetConfig:
    where = f"fleet[{index}]"
    known = {"uri", "ids", "telemetry_hz", "lost_after", "connect_timeout", "options", "starts"}
    table = _take(raw, where, known)
    if "uri" not in table:
        raise ConfigError(f"{where}.uri is missing: every fleet needs a link URI")
    uri = _string(table["uri"], f"{where}.uri")
    try:
        check_uri(uri)
    except ValueError as exc:
        raise ConfigError(f"{where}.uri: {exc}") from None
    ids = table.get("ids", [])
    if not isinstance(ids, list) or not all(isinstance(i, str) and i for i in ids):
        raise ConfigError(f"{where}.ids must be a list of non-empty strings, got {ids!r}")
    options = table.get("options", {})
    if not isinstance(options, Mapping):
        raise ConfigError(f"{where}.options must be a table, got {options!r}")
    try:  # the adapter checks its URI and options without connecting
        link_class(uri).validate_uri(uri, options)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    starts = _starts(table["starts"], where, uri, len(ids)) if "starts" in table else None
    return FleetConfig(
        uri=uri,
        ids=tuple(ids),
        telemetry_hz=_number(
            table.get("telemetry_hz", 20.0), f"{where}.telemetry_hz", positive=True
        ),
        lost_after=_number(table.get("lost_after", 1.0), f"{where}.lost_after", positive=True),
        connect_timeout=_number(
            table.get("connect_timeout", 10.0), f"{where}.connect_timeout", positive=True
        ),
        options=dict(options),
        starts=starts,
    )


def _starts(raw: Any, where: str, uri: str, n_ids: int) -> tuple[tuple[float, float, float], ...]:
    """Start pads of a simulated fleet: one [x, y] or [x, y, z] per id."""
    if not link_class(uri).simulated:
        raise ConfigError(
            f"{where}.starts is only for sim:// fleets (real vehicles are where they are)"
        )
    if not isinstance(raw, list) or len(raw) != n_ids:
        raise ConfigError(
            f"{where}.starts must list one [x, y] or [x, y, z] per id ({n_ids}), got {raw!r}"
        )
    out: list[tuple[float, float, float]] = []
    for k, point in enumerate(raw):
        key = f"{where}.starts[{k}]"
        if not isinstance(point, list) or len(point) not in (2, 3):
            raise ConfigError(f"{key} must be [x, y] or [x, y, z], got {point!r}")
        xyz = [_number(v, key) for v in point] + [0.0] * (3 - len(point))
        out.append((xyz[0], xyz[1], xyz[2]))
    return tuple(out)


def _pem(path: Path, key: str) -> None:
    """A readable PEM file (certificate or key), else ConfigError naming ``key``."""
    try:
        head = path.read_bytes()[:1_000_000]
    except OSError as exc:
        raise ConfigError(f"{key} cannot be read: {path}: {exc.strerror}") from None
    if b"-----BEGIN " not in head:
        raise ConfigError(f"{key} is not a PEM file (no -----BEGIN line): {path}")


def _secret(table: Mapping[str, Any], base_dir: Path, where: str = "mqtt") -> str | None:
    if "command_secret" in table and "command_secret_file" in table:
        raise ConfigError(
            f"{where}.command_secret and {where}.command_secret_file exclude each other"
        )
    if "command_secret_file" in table:
        key = f"{where}.command_secret_file"
        path = base_dir / _string(table["command_secret_file"], key)
        try:
            secret = path.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) else "it is not UTF-8 text"
            raise ConfigError(f"{key} cannot be read: {path}: {why}") from None
    elif "command_secret" in table:
        key = f"{where}.command_secret"
        secret = _string(table["command_secret"], key)
    else:
        return None
    try:
        return check_secret(secret, key)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _mqtt(raw: Any, base_dir: Path = Path(".")) -> MqttConfig:
    known = {
        "url",
        "username",
        "password",
        "tls",
        "state_rate",
        "state_budget",
        "keepalive",
        "command_secret",
        "command_secret_file",
        "insecure",
    }
    if isinstance(raw, Mapping) and "command_token" in raw:
        raise ConfigError(
            "mqtt.command_token is no longer supported: set station.command_secret_file, and "
            "commands are signed (docs/bus.md)"
        )
    table = _take(raw, "mqtt", known)
    if "url" not in table:
        raise ConfigError(
            "mqtt.url is missing (e.g. mqtt://127.0.0.1:1883); omit [mqtt] for no bus"
        )
    url = _string(table["url"], "mqtt.url")
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
        raise ConfigError(
            f"mqtt.url must look like mqtt://host:port or mqtts://host:port, got {url!r}"
        )
    try:
        port = parts.port or (8883 if parts.scheme == "mqtts" else 1883)
    except ValueError:
        raise ConfigError(f"mqtt.url has a bad port: {url!r}") from None
    tls: TLSConfig | None = TLSConfig() if parts.scheme == "mqtts" else None
    if "tls" in table:
        tls_table = _take(
            table["tls"], "mqtt.tls", {"ca_file", "cert_file", "key_file", "insecure"}
        )
        for key in ("ca_file", "cert_file", "key_file"):
            if key in tls_table:
                path = base_dir / _string(tls_table[key], f"mqtt.tls.{key}")
                if not path.is_file():
                    raise ConfigError(f"mqtt.tls.{key} names a file that does not exist: {path}")
                _pem(path, f"mqtt.tls.{key}")
                tls_table[key] = str(path)
        if ("cert_file" in tls_table) != ("key_file" in tls_table):
            raise ConfigError("mqtt.tls.cert_file and mqtt.tls.key_file go together")
        insecure = tls_table.get("insecure", False)
        if not isinstance(insecure, bool):
            raise ConfigError(f"mqtt.tls.insecure must be true or false, got {insecure!r}")
        tls = TLSConfig(
            ca_file=tls_table.get("ca_file"),
            cert_file=tls_table.get("cert_file"),
            key_file=tls_table.get("key_file"),
            insecure=insecure,
        )
    username = table.get("username", parts.username)
    password = table.get("password", parts.password)
    insecure_mode = table.get("insecure", False)
    if not isinstance(insecure_mode, bool):
        raise ConfigError(f"mqtt.insecure must be true or false, got {insecure_mode!r}")
    keepalive = _number(table.get("keepalive", 10), "mqtt.keepalive", minimum=1)
    if keepalive > 65535 or keepalive != int(keepalive):
        raise ConfigError(f"mqtt.keepalive must be whole seconds 1..65535, got {keepalive:g}")
    state_rate = _number(table.get("state_rate", 10.0), "mqtt.state_rate", positive=True)
    if state_rate > 100:
        raise ConfigError(f"mqtt.state_rate must be at most 100 Hz, got {state_rate:g}")
    budget = _number(table.get("state_budget", STATE_BUDGET), "mqtt.state_budget", minimum=0)
    if budget != int(budget):
        raise ConfigError(f"mqtt.state_budget must be whole messages per second, got {budget:g}")
    return MqttConfig(
        host=parts.hostname,
        port=port,
        username=None if username is None else _string(username, "mqtt.username"),
        password=None if password is None else _string(password, "mqtt.password"),
        tls=tls,
        state_rate=state_rate,
        state_budget=int(budget),
        keepalive=int(keepalive),
        command_secret=_secret(table, base_dir),
        insecure=insecure_mode,
    )


def parse_listen(value: Any, key: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) of a listening socket; port 0: any free one."""
    text = _string(value, key)
    host, sep, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not port_text.isdigit() or int(port_text) > 65535:
        raise ConfigError(f"{key} must look like HOST:PORT (e.g. 127.0.0.1:8080), got {text!r}")
    return host, int(port_text)


def _web(raw: Any) -> WebConfig:
    table = _take(raw, "web", {"enabled", "listen"})
    enabled = table.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ConfigError(f"web.enabled must be true or false, got {enabled!r}")
    host, port = parse_listen(table.get("listen", "127.0.0.1:8080"), "web.listen")
    return WebConfig(enabled=enabled, host=host, port=port)


def _arena(raw: Any) -> Arena:
    keys = {"xmin", "xmax", "ymin", "ymax", "zmin", "zmax"}
    table = _take(raw, "station.arena", keys)
    values = {k: _number(v, f"station.arena.{k}") for k, v in table.items()}
    arena = Arena(**values)
    for axis in "xyz":
        if getattr(arena, f"{axis}max") <= getattr(arena, f"{axis}min"):
            raise ConfigError(
                f"station.arena.{axis}max must be greater than station.arena.{axis}min"
            )
    return arena


def parse_config(doc: Mapping[str, Any], base_dir: Path = Path(".")) -> StationConfig:
    """Build a StationConfig from a parsed TOML document; paths are relative to ``base_dir``."""
    top = _take(doc, "config", {"station", "fleet", "mqtt", "web"})
    station_keys = {
        "name",
        "control_rate",
        "safety_distance",
        "arena",
        "log_dir",
        "keep_logs",
        "log_every",
        "log_gzip",
        "mission_dir",
        "speed",
        "seed",
        *COMMAND_KEYS,
    }
    station = _take(top.get("station", {}), "station", station_keys)
    fleets_raw = top.get("fleet", [])
    if not isinstance(fleets_raw, list) or not fleets_raw:
        raise ConfigError("fleet is missing: add at least one [[fleet]] table with a uri")
    fleets = tuple(_fleet(raw, i) for i, raw in enumerate(fleets_raw))
    seen: dict[str, int] = {}
    for i, fleet in enumerate(fleets):
        for uid in fleet.ids:
            if uid in seen:
                raise ConfigError(
                    f"fleet[{i}].ids repeats UAV id {uid!r} (already in fleet[{seen[uid]}])"
                )
            seen[uid] = i
    arena = _arena(station["arena"]) if "arena" in station else Arena()
    for i, fleet in enumerate(fleets):
        for k, (x, y, z) in enumerate(fleet.starts or ()):
            if not (
                arena.xmin <= x <= arena.xmax
                and arena.ymin <= y <= arena.ymax
                and arena.zmin <= z <= arena.zmax
            ):
                raise ConfigError(
                    f"fleet[{i}].starts[{k}] ({x:g}, {y:g}, {z:g}) is outside station.arena"
                )
    speed = station.get("speed", "realtime")
    if not (speed in ("realtime", "max") or (isinstance(speed, int | float) and speed > 0)):
        raise ConfigError(
            f"station.speed must be 'realtime', 'max' or a positive number, got {speed!r}"
        )
    seed = station.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ConfigError(f"station.seed must be an integer, got {seed!r}")
    log_dir = base_dir / _string(station.get("log_dir", "logs"), "station.log_dir")
    if log_dir.exists() and not log_dir.is_dir():
        raise ConfigError(f"station.log_dir names a file, not a directory: {log_dir}")
    keep_logs = station.get("keep_logs", KEEP_LOGS)
    if not isinstance(keep_logs, int) or isinstance(keep_logs, bool) or keep_logs < 0:
        raise ConfigError(
            f"station.keep_logs must be a whole number >= 0 (0: keep every flight log), "
            f"got {keep_logs!r}"
        )
    log_every = station.get("log_every", 1)
    if not isinstance(log_every, int) or isinstance(log_every, bool) or log_every < 1:
        raise ConfigError(
            f"station.log_every must be a whole number of ticks >= 1, got {log_every!r}"
        )
    log_gzip = station.get("log_gzip", False)
    if not isinstance(log_gzip, bool):
        raise ConfigError(f"station.log_gzip must be true or false, got {log_gzip!r}")
    secret, insecure, mqtt = _command_policy(station, top.get("mqtt"), base_dir)
    return StationConfig(
        name=_topic_level(station.get("name", "gcs"), "station.name"),
        fleets=fleets,
        mqtt=mqtt,
        command_secret=secret,
        insecure=insecure,
        control_rate=_number(
            station.get("control_rate", 50.0), "station.control_rate", positive=True
        ),
        safety_distance=_number(
            station.get("safety_distance", 0.3), "station.safety_distance", positive=True
        ),
        arena=arena,
        log_dir=log_dir,
        keep_logs=keep_logs,
        log_every=log_every,
        log_gzip=log_gzip,
        mission_dir=base_dir
        / _string(station.get("mission_dir", "missions"), "station.mission_dir"),
        speed=str(speed),
        seed=seed,
        web=_web(top["web"]) if "web" in top else WebConfig(),
    )


COMMAND_KEYS = ("command_secret", "command_secret_file", "insecure")


def _command_policy(
    station: Mapping[str, Any], mqtt_raw: Any, base_dir: Path
) -> tuple[str | None, bool, MqttConfig | None]:
    """The command secret and insecure flag, from ``[station]`` (their home: they govern the
    web console as well as the bus) or from ``[mqtt]`` (where older configs have them), never
    both; the bus's config carries the same values."""
    mqtt = _mqtt(mqtt_raw, base_dir) if mqtt_raw is not None else None
    here = [k for k in COMMAND_KEYS if k in station]
    if not here:
        if mqtt is None:
            return None, False, None
        return mqtt.command_secret, mqtt.insecure, mqtt
    there = [k for k in COMMAND_KEYS if isinstance(mqtt_raw, Mapping) and k in mqtt_raw]
    if there:
        raise ConfigError(
            f"station.{here[0]} and mqtt.{there[0]} both set who may command: keep them in "
            "[station] only"
        )
    insecure = station.get("insecure", False)
    if not isinstance(insecure, bool):
        raise ConfigError(f"station.insecure must be true or false, got {insecure!r}")
    secret = _secret(station, base_dir, "station")
    if mqtt is not None:
        mqtt = replace(mqtt, command_secret=secret, insecure=insecure)
    return secret, insecure, mqtt


def load_config(path: str | Path) -> StationConfig:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    try:
        return parse_config(doc, base_dir=path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
