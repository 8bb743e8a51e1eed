"""docs/configuration.md is generated from the config dataclasses and must not be stale."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from edgeis.configdoc import field_meanings, render, unit_of

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_configuration_reference_is_up_to_date():
    assert DOC.read_text() == render(), (
        "docs/configuration.md is stale: python -m edgeis.configdoc > docs/configuration.md"
    )


def test_every_key_of_both_files_is_listed():
    from edgeis.client.config import ClientConfig
    from edgeis.server.config import ServerConfig

    text = render()
    for cls in (ServerConfig, ClientConfig):
        for name in cls.__dataclass_fields__:
            assert f"| `{name}` |" in text, name


@dataclass(frozen=True)
class _Example:
    """An example.

    wait_ms: how long to wait. low / high: the range, pixels. name: who it is
    (a: b, not a key).
    """

    wait_ms: float = 1.0
    low: int = 0
    high: int = 1
    name: str = ""
    other: int = 0


def test_meanings_are_read_from_the_docstring():
    meanings = field_meanings(_Example)
    assert meanings["wait_ms"] == "how long to wait."
    assert meanings["low"] == meanings["high"] == "the range, pixels."
    assert meanings["name"] == "who it is (a: b, not a key)."
    assert meanings["other"] == ""
    assert [unit_of(n) for n in ("wait_ms", "rate_per_s", "t_s", "size_px", "n")] == [
        "ms", "1/s", "s", "px", ""
    ]  # fmt: skip
