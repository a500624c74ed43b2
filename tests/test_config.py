"""Station config: the example loads; every problem is one sentence naming the key."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from gcs.station.config import ConfigError, load_config, parse_config

ROOT = Path(__file__).resolve().parents[1]


def test_example_config_loads() -> None:
    cfg = load_config(ROOT / "examples" / "gcs.toml")
    assert cfg.name == "arena1"
    assert cfg.fleets[0].uri == "sim://"
    assert cfg.uav_ids == ("cf1", "cf2", "cf3", "cf4", "cf5", "cf6")
    assert cfg.fleets[0].starts is not None and cfg.fleets[0].starts[1] == (1.75, 0.8, 0.0)
    assert cfg.mqtt is not None and (cfg.mqtt.host, cfg.mqtt.port) == ("127.0.0.1", 1883)
    assert cfg.mission_dir == ROOT / "examples" / ".." / "missions"
    assert cfg.arena.xmax == 3.5


def test_several_fleets_and_tls() -> None:
    cfg = parse_config(
        {
            "fleet": [
                {"uri": "udp://127.0.0.1:19850-19854", "ids": ["cf1", "cf2"]},
                {"uri": "udpin:0.0.0.0:14550", "ids": ["px4-1"], "options": {"retries": 5}},
            ],
            "mqtt": {"url": "mqtts://broker.local", "username": "u", "password": "p"},
        }
    )
    assert cfg.uav_ids == ("cf1", "cf2", "px4-1")
    assert cfg.mqtt is not None and cfg.mqtt.port == 8883 and cfg.mqtt.tls is not None
    assert cfg.fleets[1].options == {"retries": 5}


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ({}, "fleet is missing"),
        ({"fleet": [{}]}, "fleet[0].uri is missing"),
        ({"fleet": [{"uri": "nonsense"}]}, "fleet[0].uri"),
        ({"fleet": [{"uri": "bogus://x"}]}, "unknown link scheme 'bogus'"),
        ({"fleet": [{"uri": "sim://", "colour": "red"}]}, "fleet[0].colour is not a known key"),
        ({"fleet": [{"uri": "sim://", "ids": "uav1"}]}, "fleet[0].ids must be a list"),
        (
            {"fleet": [{"uri": "sim://", "ids": ["a"]}, {"uri": "sim://", "ids": ["a"]}]},
            "fleet[1].ids repeats UAV id 'a'",
        ),
        ({"fleet": [{"uri": "sim://"}], "station": {"control_rate": 0}}, "station.control_rate"),
        ({"fleet": [{"uri": "sim://"}], "station": {"control_rate": "fast"}}, "must be a number"),
        ({"fleet": [{"uri": "sim://"}], "station": {"speed": "warp"}}, "station.speed"),
        (
            {"fleet": [{"uri": "sim://"}], "station": {"arena": {"xmin": 2, "xmax": 1}}},
            "station.arena.xmax must be greater",
        ),
        ({"fleet": [{"uri": "sim://"}], "mqtt": {}}, "mqtt.url is missing"),
        ({"fleet": [{"uri": "sim://"}], "mqtt": {"url": "http://x"}}, "mqtt.url must look like"),
        ({"fleet": [{"uri": "sim://"}], "mqtt": {"url": "mqtt://h:99999"}}, "bad port"),
        (
            {"fleet": [{"uri": "sim://"}], "mqtt": {"url": "mqtt://h", "tls": {"ca_file": "/no"}}},
            "mqtt.tls.ca_file names a file that does not exist",
        ),
        ({"fleet": [{"uri": "sim://"}], "extra": 1}, "config.extra is not a known key"),
        (
            {"fleet": [{"uri": "udp://127.0.0.1:19850", "ids": ["a"], "starts": [[1, 1]]}]},
            "fleet[0].starts is only for sim:// fleets",
        ),
        (
            {"fleet": [{"uri": "sim://", "ids": ["a", "b"], "starts": [[1, 1]]}]},
            "fleet[0].starts must list one [x, y] or [x, y, z] per id (2)",
        ),
        (
            {"fleet": [{"uri": "sim://", "ids": ["a"], "starts": [[1, "x"]]}]},
            "fleet[0].starts[0] must be a number",
        ),
        (
            {"fleet": [{"uri": "sim://", "ids": ["a"], "starts": [[9, 1]]}]},
            "fleet[0].starts[0] (9, 1, 0) is outside station.arena",
        ),
    ],
)
def test_bad_config_is_one_clear_sentence(doc: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(doc)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[station\nname = 1\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(bad)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('[[fleet]]\nuri = "sim://"\n[station]\nname = 5\n')
    with pytest.raises(ConfigError, match=r"wrong.toml: station.name must be a non-empty string"):
        load_config(wrong)


SIM = {"uri": "sim://"}


def mqtt(**kw: Any) -> dict[str, Any]:
    return {"fleet": [SIM], "mqtt": {"url": "mqtt://127.0.0.1", **kw}}


def station(**kw: Any) -> dict[str, Any]:
    return {"fleet": [SIM], "station": kw}


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ({"fleet": [{"uri": "udp://127.0.0.1:99999"}]}, "fleet[0]: UDP port in"),
        ({"fleet": [{"uri": "udp://127.0.0.1:19855-19850"}]}, "ends (19850) before it starts"),
        ({"fleet": [{"uri": "radio://0/80/2M/E7E7E7E705-01"}]}, "before it starts"),
        ({"fleet": [{"uri": "udpin:"}]}, "fleet[0]: MAVLink URI 'udpin:' must be udpin:HOST:PORT"),
        ({"fleet": [{"uri": "udpin:0.0.0.0:99999"}]}, "port 99999 outside 1..65535"),
        ({"fleet": [{"uri": "udpin:0.0.0.0:14550?signing_key=zz"}]}, "signing key must be 64"),
        (
            {"fleet": [{"uri": "udpin:0.0.0.0:14550", "options": {"signing_key": "zz"}}]},
            "signing key must be 64",
        ),
        (
            {"fleet": [{"uri": "udpin:0.0.0.0:14550", "options": {"flavour": "px4"}}]},
            "unknown MAVLink option 'flavour'",
        ),
        (
            {"fleet": [{"uri": "udp://127.0.0.1:19850", "options": {"colour": "red"}}]},
            "unknown Crazyflie link option 'colour'",
        ),
        (
            {"fleet": [{"uri": "sim://", "options": {"noise": 1}}]},
            "sim:// takes no adapter options",
        ),
        ({"fleet": [{"uri": "sim://?n=-3"}]}, "fleet[0]: option n in 'sim://?n=-3' must be at"),
        ({"fleet": [{"uri": "sim://?warp=9"}]}, "unknown option 'warp'"),
        (station(name="+"), "station.name must be one MQTT topic level"),
        (station(name="a/#"), "station.name must be one MQTT topic level"),
        (station(name="a\0b"), "station.name must be one MQTT topic level"),
        (station(name=""), "station.name must be a non-empty string"),
        (mqtt(keepalive=1e12), "mqtt.keepalive must be whole seconds 1..65535"),
        (mqtt(keepalive=0), "mqtt.keepalive must be at least 1"),
        (mqtt(state_rate=1e9), "mqtt.state_rate must be at most 100 Hz"),
        (mqtt(state_budget=-5), "mqtt.state_budget must be at least 0"),
        (mqtt(state_budget=2.5), "mqtt.state_budget must be whole messages per second"),
        (mqtt(state_budget="all"), "mqtt.state_budget must be a number"),
        (mqtt(insecure="yes"), "mqtt.insecure must be true or false"),
        (mqtt(command_token="x"), "mqtt.command_token is no longer supported"),
        (mqtt(command_secret="short"), "mqtt.command_secret must be at least 16 bytes"),
        (
            mqtt(command_secret="a" * 16, command_secret_file="f"),
            "exclude each other",
        ),
        (mqtt(command_secret_file="/nonexistent/s"), "mqtt.command_secret_file cannot be read"),
        (station(command_secret="short"), "station.command_secret must be at least 16 bytes"),
        (station(insecure="yes"), "station.insecure must be true or false"),
        (station(keep_logs=-1), "station.keep_logs must be a whole number >= 0"),
        (station(keep_logs=2.5), "station.keep_logs must be a whole number >= 0"),
        (station(keep_logs=True), "station.keep_logs must be a whole number >= 0"),
        (
            {**mqtt(insecure=True), "station": {"command_secret": "a" * 16}},
            "station.command_secret and mqtt.insecure both set who may command",
        ),
    ],
)
def test_configs_are_validated_completely(doc: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(doc)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_files_named_by_the_config_are_checked(tmp_path: Path) -> None:
    not_pem = tmp_path / "ca.pem"
    not_pem.write_text("hello\n")
    (tmp_path / "flights").write_text("a file where the log directory should be\n")
    cases = [
        (mqtt(tls={"ca_file": str(not_pem)}), "mqtt.tls.ca_file is not a PEM file"),
        (mqtt(tls={"ca_file": str(tmp_path)}), "mqtt.tls.ca_file names a file that does not"),
        (station(log_dir=str(tmp_path / "flights")), "station.log_dir names a file"),
    ]
    for doc, needle in cases:
        with pytest.raises(ConfigError) as err:
            parse_config(doc)
        assert needle in str(err.value)
    secret = tmp_path / "command.secret"
    secret.write_text("  0123456789abcdef0123  \n")
    cfg = parse_config(mqtt(command_secret_file="command.secret", username="u"), tmp_path)
    assert cfg.mqtt is not None and cfg.mqtt.command_secret == "0123456789abcdef0123"
    assert "0123456789abcdef0123" not in repr(cfg)  # nor the password: never in a log line
    with_password = parse_config(mqtt(password="hunter2-hunter2"))
    assert "hunter2" not in repr(with_password)
    # the secret's home is [station]; the bus gets the same one
    in_station = {"command_secret_file": "command.secret"}
    home = parse_config({**mqtt(username="u"), "station": in_station}, tmp_path)
    assert home.command_secret == "0123456789abcdef0123" and not home.insecure
    assert home.mqtt is not None and home.mqtt.command_secret == home.command_secret
    assert cfg.command_secret == cfg.mqtt.command_secret  # the older place, the same meaning


def test_mission_lists_have_limits() -> None:
    from gcs.missionfile import MissionError, parse_mission

    fleet = [{"id": f"u{k}", "start": [0.5 + k % 30 * 0.1, 0.5, 0.0]} for k in range(3)]
    base: dict[str, Any] = {
        "type": "navigation",
        "fleet": fleet,
        "formation": {"kind": "triangle", "spacing": 1.0},
    }
    cases = [
        ({**base, "navigation": {"landmarks": [[1.5, 1.5]] * 10_000}}, "landmarks", 10_000),
        ({**base, "fleet": fleet * 400}, "fleet", 1200),
        (
            {**base, "type": "trajectory", "trajectory": {"path": "waypoints", "speed": 0.5,
             "waypoints": [[1.0, 1.0], [2.0, 2.0]] * 600}},
            "trajectory.waypoints",
            1200,
        ),
    ]  # fmt: skip
    for doc, field, n in cases:
        with pytest.raises(MissionError) as err:
            parse_mission(doc)
        assert f"{field} has {n} entries; at most 1000" in str(err.value), str(err.value)
    laps = {**base, "type": "trajectory", "trajectory": {"path": "circle", "speed": 0.5}}
    laps["trajectory"]["laps"] = 10**9
    with pytest.raises(MissionError, match=r"trajectory\.laps must be at most 1000"):
        parse_mission(laps)


def test_every_adapter_validates_its_uri_without_connecting() -> None:
    from gcs.links.base import Link
    from gcs.links.registry import link_class

    good = [
        ("sim://?n=3&noise=0.01", {}),
        ("udp://127.0.0.1:19850-19854?rate=50", {"mode": "hl"}),
        ("radio://0/80/2M/E7E7E7E701-05", {}),
        ("udpin:0.0.0.0:14550?n=2", {"signing_key": "00" * 32, "retries": 2}),
        ("serial:/dev/does-not-exist:57600", {}),  # nothing is opened
        ("tcp:127.0.0.1:1", {}),  # nothing is connected
    ]
    for uri, options in good:
        cls = link_class(uri)
        assert cls.validate_uri is not Link.validate_uri, cls
        cls.validate_uri(uri, options)
    for uri, options, needle in [
        ("udp://127.0.0.1:19850", {"rate": 1000}, "0.4..100 Hz"),
        ("udpin:0.0.0.0:14550", {"sysid": 0}, "sysid must be in [1, 255]"),
        ("tcp:host:port", {}, "non-numeric port"),
    ]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            link_class(uri).validate_uri(uri, options)
