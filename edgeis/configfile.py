"""TOML config files checked against the config dataclasses, key by key.

TOML values are checked against the type hints of the dataclass a table builds (``int``,
``float``, ``bool``, ``str``, ``Path``, ``Literal[...]``, ``tuple[str, ...]``, ``tuple[int, int]``,
``X | None``, nested dataclasses as sub-tables) before any dataclass is built, so a wrong value
is refused with the file, the key and the type it should have::

    deploy/server.toml: max_batch must be an integer, got 2.5 (float)
    deploy/client.toml: [encoding] tile_size must be an integer, got 'big' (string)

The choices and bounds a field declares (``edgeis.configspec.setting``) are checked here too,
with the table named, in the same words as the dataclass uses for a flag's value; cross-field
rules stay in each dataclass's ``__post_init__``, and their ValueError gets the file's name in
front. ``bool`` is not accepted where a number is expected (Python counts it as an int). The
values are then converted by the same hints (arrays to tuples, strings to paths, tables to
their dataclasses), so no config needs a loader of its own.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from edgeis.configspec import problem, spec_of

T = TypeVar("T")


class ConfigError(ValueError):
    """A config file that cannot be used; the message names the file and the key."""


_TOML_TYPE_NAMES = {
    bool: "boolean",
    int: "integer",
    float: "float",
    str: "string",
    list: "array",
    dict: "table",
}


def _toml_type(value: Any) -> str:
    return _TOML_TYPE_NAMES.get(type(value), type(value).__name__)


def _toml_repr(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _optional_inner(hint: Any) -> Any:
    """``X`` of ``X | None`` (TOML has no null, so a given value must be an X); else ``hint``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(inner) == 1:
            return inner[0]
    return hint


def describe_type(hint: Any, *, note_optional: bool = False) -> str:
    """The type a value of ``hint`` must have, in words ("an integer", "one of 'a', 'b'");
    ``note_optional`` adds " (optional)" for ``X | None``."""
    optional = note_optional and _optional_inner(hint) is not hint
    hint = _optional_inner(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        text = "one of " + ", ".join(repr(a) for a in args)
    elif origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        text = f"an array of {describe_type(args[0]).removeprefix('a ').removeprefix('an ')}s"
    elif origin is tuple and len(set(args)) == 1:
        text = f"an array of {len(args)} {describe_type(args[0]).split(' ', 1)[1]}s"
    elif origin is tuple:
        text = f"an array of {len(args)}: " + ", ".join(
            describe_type(a).removeprefix("a ").removeprefix("an ") for a in args
        )
    elif dataclasses.is_dataclass(hint):
        text = "a table"
    else:
        text = {
            bool: "a boolean",
            int: "an integer",
            float: "a number",
            str: "a string",
            Path: "a path (string)",
        }.get(hint, getattr(hint, "__name__", str(hint)))
    return text + (" (optional)" if optional else "")


def _matches(hint: Any, value: Any) -> bool:
    hint = _optional_inner(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return value in args
    if origin is tuple:
        if not isinstance(value, list):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches(args[0], item) for item in value)
        return len(value) == len(args) and all(
            _matches(a, item) for a, item in zip(args, value, strict=True)
        )
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint in (str, Path):
        return isinstance(value, str)
    if dataclasses.is_dataclass(hint):
        return isinstance(value, dict)
    return True  # a type no TOML value describes: left to the dataclass


def check_table(cls: type, table: Mapping[str, Any], where: str = "") -> None:
    """Refuse keys ``cls`` does not have, values of the wrong type or outside their declared
    choices and bounds (``edgeis.configspec``) and missing required keys, recursing into the
    sub-tables of dataclass fields; ``where`` ("[segmenter]") prefixes the key in errors."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{where} " if where else ""
    unknown = sorted(set(table) - set(fields))
    if unknown:
        known = ", ".join(fields)
        raise ConfigError(f"{prefix}unknown key(s) {', '.join(unknown)}; known: {known}")
    for name, f in fields.items():
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and name not in table:
            raise ConfigError(f"{where or 'the file'} needs {name}")
    for key, value in table.items():
        hint = hints[key]
        if not _matches(hint, value):
            got = f"{_toml_repr(value)} ({_toml_type(value)})"
            raise ConfigError(f"{prefix}{key} must be {describe_type(hint)}, got {got}")
        spec = spec_of(fields[key])
        unset = spec is not None and spec.zero_is_none and value == 0
        reason = None if unset else problem(fields[key], value)
        if reason is not None:
            raise ConfigError(prefix + reason)
        inner = _optional_inner(hint)
        if dataclasses.is_dataclass(inner):
            check_table(inner, value, sub_table(where, key))


def sub_table(where: str, key: str) -> str:
    """The name of table ``key`` inside table ``where`` ("[segmenter]" + "acceleration" ->
    "[segmenter.acceleration]"; "" is the top level)."""
    return f"[{where.strip('[]')}.{key}]" if where else f"[{key}]"


def _converted(hint: Any, value: Any, field: dataclasses.Field[Any] | None) -> Any:
    """A checked TOML value as the field's type: arrays as tuples, strings as Paths, tables as
    their dataclasses; 0 where it means unset, and "" for an optional path, as None."""
    spec = spec_of(field) if field is not None else None
    optional = _optional_inner(hint) is not hint
    hint = _optional_inner(hint)
    if spec is not None and spec.zero_is_none and value == 0:
        return None
    if dataclasses.is_dataclass(hint):
        return from_table(hint, value)
    if hint is Path:
        return None if optional and value == "" else Path(value)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        return tuple(_converted(a, v, None) for a, v in zip(items, value, strict=True))
    if hint is float:
        return float(value)
    return value


def from_table(cls: type[T], table: Mapping[str, Any]) -> T:
    """``cls`` built from a parsed TOML table that ``check_table`` accepted."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {k: _converted(hints[k], v, fields[k]) for k, v in table.items()}
    return cls(**values)


def config_from_mapping(cls: type[T], table: Mapping[str, Any]) -> T:
    """``cls`` from a parsed TOML document, checked key by key (ConfigError, a ValueError,
    naming the table and the key of the first bad value)."""
    check_table(cls, table)
    return from_table(cls, table)


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML document at ``path``; ConfigError naming the file if it cannot be read."""
    try:
        with path.open("rb") as file:
            return tomllib.load(file)
    except OSError as error:
        raise ConfigError(f"{path}: cannot read ({error.strerror or error})") from error
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from error


def load_config(path: Path, cls: type[T]) -> T:
    """``cls`` from the TOML file at ``path``; every error (a type, a range, an unknown key) is a
    ConfigError that starts with the file's name."""
    data = read_toml(path)
    try:
        return config_from_mapping(cls, data)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{path}: {error}") from error


def require_file(path: Path | None, what: str) -> None:
    """ConfigError naming ``what`` (a flag, "--zenoh-config") unless ``path`` is None or a file."""
    if path is not None and not path.is_file():
        raise ConfigError(f"{what} {path}: no such file")
