"""``docs/configuration.md`` from the config dataclasses: every TOML key, its type, default, unit
and meaning, so the reference cannot drift from the code.

    python -m edgeis.configdoc > docs/configuration.md

The meaning of a key is read from its dataclass's docstring, whose fields are described as
``name: what it is.`` (or ``a / b: what they are.``, ``a + b: what they are together.``); the
unit from the key's suffix (``_ms``, ``_s``, ``_px``, ``_bytes``, ``_per_s``).
``tests/test_configdoc.py`` fails when the committed file differs from what this prints.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from edgeis.client.config import ClientConfig
from edgeis.configfile import _optional_inner, describe_type
from edgeis.server.config import ServerConfig

FILES: tuple[tuple[str, str, type], ...] = (
    ("Server", "edgeis-server --config FILE (deploy/server.toml)", ServerConfig),
    ("Device", "edgeis-client --config FILE (deploy/client.toml)", ClientConfig),
)
"""The two TOML files: a title, how the file is passed, and the dataclass of its top level."""

_UNITS = (("_per_s", "1/s"), ("_ms", "ms"), ("_s", "s"), ("_px", "px"), ("_bytes", "bytes"))
_GROUP = re.compile(r"(?<![\w.`])([a-z][a-z0-9_]*(?: [/+] [a-z][a-z0-9_]*)*):(?=\s)")
_SPECIAL_DEFAULTS: dict[tuple[type, str], str] = {
    # what an unset value means where the dataclass's own default is a stand-in
    (ClientConfig, "zenoh"): "a peer connecting to tcp/127.0.0.1:7447",
    (ServerConfig, "zenoh"): "a peer listening on tcp/127.0.0.1:7447",
}


def unit_of(name: str) -> str:
    """The unit a key's name states by its suffix ("" when it states none)."""
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "")


def field_meanings(cls: type) -> dict[str, str]:
    """Field name -> its description in ``cls``'s docstring ("" where it has none)."""
    text = " ".join((cls.__doc__ or "").split("\n", 1)[-1].split())
    names = {f.name for f in dataclasses.fields(cls)}
    groups = []
    for match in _GROUP.finditer(text):
        members = re.split(r" [/+] ", match.group(1))
        if all(m in names for m in members):
            groups.append((match.start(), match.end(), members))
    meanings: dict[str, str] = {}
    for n, (_, end, members) in enumerate(groups):
        stop = groups[n + 1][0] if n + 1 < len(groups) else len(text)
        for member in members:
            meanings.setdefault(member, text[end:stop].strip())
    return {name: meanings.get(name, "") for name in names}


def _toml_value(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str | Path):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and value.is_integer() and abs(value) >= 1e6:
        return f"{value:.0f}"
    return repr(value)


def _default(cls: type, f: dataclasses.Field[Any]) -> str:
    special = _SPECIAL_DEFAULTS.get((cls, f.name))
    if special is not None:
        return special
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return "its table's defaults"
    return _toml_value(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def tables(cls: type, where: str) -> Iterator[str]:
    """Markdown sections of ``cls``'s table (``where``: "[segmenter]", "" for the top level)
    and, after it, of every sub-table a field of it holds."""
    hints = typing.get_type_hints(cls)
    meanings = field_meanings(cls)
    heading = where or "top level"
    lines = [f"### `{heading}`" if where else f"### {heading}", "",
             "| key | type | default | unit | meaning |", "|---|---|---|---|---|"]  # fmt: skip
    nested = []
    for f in dataclasses.fields(cls):
        inner = _optional_inner(hints[f.name])
        sub = f"[{where.strip('[]')}.{f.name}]" if where else f"[{f.name}]"
        kind = f"table `{sub}`" if dataclasses.is_dataclass(inner) else describe_type(
            hints[f.name], note_optional=True
        )  # fmt: skip
        if dataclasses.is_dataclass(inner):
            nested.append((inner, sub))
        row = (f.name, kind, _default(cls, f), unit_of(f.name), meanings[f.name])
        lines.append("| " + " | ".join(_cell(c) if c else "" for c in (
            f"`{row[0]}`", row[1], f"`{row[2]}`" if row[2] else "", row[3], row[4]
        )) + " |")  # fmt: skip
    yield "\n".join(lines)
    for inner, sub in nested:
        yield from tables(inner, sub)


def render() -> str:
    """The whole of ``docs/configuration.md``."""
    parts = [
        "# Configuration reference",
        "",
        "Generated by `python -m edgeis.configdoc` from the config dataclasses; "
        "`tests/test_configdoc.py` fails when this file is stale. Both programs read one TOML "
        "file (`--config`), and command-line flags override it. Every key is optional; a key "
        "the program does not know, or a value of the wrong type, is refused with the file, "
        "the key and the type it should have. TOML has no null: leave a key out for `unset`.",
        "",
        "Checked examples: `deploy/server.toml`, `deploy/client.toml`, "
        "`deploy/site-two-servers/`, `deploy/secure/`.",
    ]
    for title, usage, cls in FILES:
        parts += ["", f"## {title}: `{usage}`", ""]
        parts += ["\n\n".join(tables(cls, ""))]
    return "\n".join(parts) + "\n"


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

