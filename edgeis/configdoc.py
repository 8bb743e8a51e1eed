"""``docs/configuration.md`` from the config dataclasses: every TOML key, its type, default, unit
and meaning, so the reference cannot drift from the code.

    python -m edgeis.configdoc > docs/configuration.md

A key's meaning, unit, bounds, default and flag come from its field's declaration
(``edgeis.configspec.setting``) and the flags derived from it (``edgeis.configflags``). A
dataclass that declares its fields plainly (the zenoh session's) has its meanings read from its
docstring, whose fields are described as ``name: what it is.`` (or ``a / b: what they are.``,
``a + b: what they are together.``), and its units from the keys' suffixes.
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
from edgeis.configfile import _optional_inner, describe_type, sub_table
from edgeis.configflags import Flag, walk
from edgeis.configspec import bounds_text, default_of, spec_of, unit, unit_of
from edgeis.server.config import ServerConfig

FILES: tuple[tuple[str, str, type], ...] = (
    ("Server", "edgeis-server --config FILE (deploy/server.toml)", ServerConfig),
    ("Device", "edgeis-client --config FILE (deploy/client.toml)", ClientConfig),
)
"""The two TOML files: a title, how the file is passed, and the dataclass of its top level."""

_GROUP = re.compile(r"(?<![\w.`])([a-z][a-z0-9_]*(?: [/+] [a-z][a-z0-9_]*)*):(?=\s)")

__all__ = ["field_meanings", "render", "unit_of"]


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


_REQUIRED = object()


def _class_default(f: dataclasses.Field[Any]) -> Any:
    try:
        return default_of(f)
    except KeyError:
        return _REQUIRED


def _default(f: dataclasses.Field[Any], value: Any) -> str:
    if value is _REQUIRED:
        return "required"
    spec = spec_of(f)
    if spec is not None and spec.default_words is not None:
        return spec.default_words
    if dataclasses.is_dataclass(value):
        return "its table's defaults"
    return _toml_value(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _kind(f: dataclasses.Field[Any], hint: Any, sub: str) -> str:
    """The key's type in words, with the choices and bounds it declares."""
    if dataclasses.is_dataclass(_optional_inner(hint)):
        return f"table `{sub}`"
    spec = spec_of(f)
    if spec is not None and spec.choices is not None:
        return "one of " + ", ".join(repr(c) for c in spec.choices)
    kind = describe_type(hint, note_optional=True)
    if spec is not None and bounds_text(spec):
        kind += f", {bounds_text(spec)}"
    return kind


def tables(cls: type, where: str, base: Any, options: dict[str, str], path: str = ""
           ) -> Iterator[str]:  # fmt: skip
    """Markdown sections of ``cls``'s table (``where``: "[segmenter]", "" for the top level;
    ``base``: the instance whose values are the defaults; ``options``: dotted path -> flag)
    and, after it, of every sub-table a field of it holds."""
    hints = typing.get_type_hints(cls)
    meanings = field_meanings(cls)
    heading = where or "top level"
    lines = [f"### `{heading}`" if where else f"### {heading}", "",
             "| key | type | default | unit | flag | meaning |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    nested = []
    for f in dataclasses.fields(cls):
        dotted = f"{path}.{f.name}" if path else f.name
        inner = _optional_inner(hints[f.name])
        sub = sub_table(where, f.name)
        value = getattr(base, f.name) if base is not None else _class_default(f)
        if dataclasses.is_dataclass(inner):
            nested.append((inner, sub, value, dotted))
        spec = spec_of(f)
        meaning = spec.help if spec is not None else meanings[f.name]
        in_unit = unit(f) if not dataclasses.is_dataclass(inner) else ""
        option = options.get(dotted, "")
        row = (f"`{f.name}`", _kind(f, hints[f.name], sub), f"`{_default(f, value)}`", in_unit,
               f"`{option}`" if option else "", meaning)  # fmt: skip
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    yield "\n".join(lines)
    for inner, sub, value, dotted in nested:
        yield from tables(inner, sub, value, options, dotted)


def render() -> str:
    """The whole of ``docs/configuration.md``."""
    parts = [
        "# Configuration reference",
        "",
        "Generated by `python -m edgeis.configdoc` from the config dataclasses; "
        "`tests/test_configdoc.py` fails when this file is stale. Both programs read one TOML "
        "file (`--config`), and command-line flags override it: each key's flag is listed "
        "beside it (the zenoh session's flags are `--mode`, `--connect`, `--listen`, "
        "`--multicast-scouting` and `--zenoh-config`). Every key is optional; a key the "
        "program does not know, a value of the wrong type, or one outside the bounds listed, "
        "is refused with the file, the key and what it should be, in the same words as for "
        "its flag. TOML has no null: leave a key out for `unset`.",
        "",
        "Checked examples: `deploy/server.toml`, `deploy/client.toml`, "
        "`deploy/site-two-servers/`, `deploy/secure/`.",
    ]
    for title, usage, cls in FILES:
        parts += ["", f"## {title}: `{usage}`", ""]
        options = {i.path: i.option for i in walk(cls) if isinstance(i, Flag)}
        parts += ["\n\n".join(tables(cls, "", cls(), options))]
    return "\n".join(parts) + "\n"


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
