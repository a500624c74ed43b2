"""On/off link options: one spelling rule, and a bad value refused naming the option."""

from __future__ import annotations

import pytest

from gcs.links.crazyflie.uri import normalize_options
from gcs.links.flags import parse_flag
from gcs.links.mavlink.config import validate


@pytest.mark.parametrize(
    ("value", "want"),
    [(True, True), (False, False), ("1", True), ("On", True), (" yes ", True), ("TRUE", True),
     ("0", False), ("off", False), ("No", False), ("false", False), ("2", None), ("", None),
     ("maybe", None), (None, None)],
)  # fmt: skip
def test_flags_are_spelled_one_way(value: object, want: bool | None) -> None:
    assert parse_flag(value) is want


def test_adapters_refuse_a_bad_flag_naming_the_option() -> None:
    assert normalize_options({"partial": "yes", "reconnect": "0"})["partial"] is True
    with pytest.raises(ValueError, match="option reconnect of 'radio://0' must be 0 or 1"):
        normalize_options({"reconnect": "sometimes"}, "radio://0")
    validate({"require_failsafes": "off"}, {})
    with pytest.raises(ValueError, match="require_failsafes must be true or false, got 'x'"):
        validate({"require_failsafes": "x"}, {})
