"""On/off options of link URIs and adapter options: one spelling rule for every adapter."""

from __future__ import annotations

TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off")


def parse_flag(value: object) -> bool | None:
    """A bool, or 1/true/yes/on and 0/false/no/off in any case, as a bool; None for anything
    else (the caller says which option it was)."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    return True if text in TRUE else False if text in FALSE else None
