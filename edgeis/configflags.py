"""Command-line flags derived from the config dataclasses, so each flag is declared once.

``add_config_flags(parser, ServerConfig)`` adds one flag per field that declares one
(``edgeis.configspec.setting``): its name (the field's in kebab case, or the one declared), its
type, choices, help and default all come from the field; a nested table's fields get a group of
their own and the table's flag prefix (``--accel-pruning`` for ``[segmenter.acceleration]``
``pruning``). ``apply_flags(config, args)`` is the config (from its TOML file or the defaults)
with the flags that were given put in; a value outside the field's choices or bounds is refused
naming the flag, in the same words as a file's ("--max-batch: max_batch must be 1..4096, got
0"), and the dataclass checks its cross-field rules as it does for a file. Every flag defaults
to None, meaning "not given": a flag never overrides the file with a default.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from edgeis.configfile import _optional_inner, sub_table
from edgeis.configspec import Spec, default_of, help_text, problem, spec_of, unit

T = TypeVar("T")
_DEST = "config:"


@dataclass(frozen=True)
class Flag:
    """One derived flag: the option string, the dotted path of its field ("segmenter.name"),
    the field and its type hint, and the default shown (the value the field has in the
    top-level dataclass's default)."""

    option: str
    path: str
    field: dataclasses.Field[Any]
    hint: Any
    default: Any

    @property
    def dest(self) -> str:
        return _DEST + self.path


@dataclass(frozen=True)
class Table:
    """A nested table reached by flags: its dotted path, TOML name, dataclass and the Spec of
    the field holding it."""

    path: str
    where: str
    cls: type
    spec: Spec


def _kebab(name: str) -> str:
    return name.replace("_", "-")


def walk(
    cls: type, base: Any | None = None, *, path: str = "", where: str = "", prefix: str = "",
    rename: Mapping[str, str] | None = None,
) -> Iterator[Flag | Table]:  # fmt: skip
    """Every flag of ``cls``'s fields, and of its nested tables (each ``Table`` first, then its
    flags), in declaration order; ``base``: the instance whose values are the defaults shown."""
    base = base if base is not None else cls()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        spec = spec_of(f)
        if spec is None or spec.flag is None:
            continue
        hint = hints[f.name]
        inner = _optional_inner(hint)
        dotted = f"{path}.{f.name}" if path else f.name
        if dataclasses.is_dataclass(inner):
            value = getattr(base, f.name)
            yield Table(dotted, sub_table(where, f.name), inner, spec)
            yield from walk(inner, value if value is not None else inner(), path=dotted,
                            where=sub_table(where, f.name), prefix=prefix + spec.flag,
                            rename=spec.rename)  # fmt: skip
            continue
        name = (rename or {}).get(f.name) or spec.flag or _kebab(f.name)
        yield Flag("--" + (name if f.name in (rename or {}) else prefix + name), dotted, f, hint,
                   getattr(base, f.name))  # fmt: skip


_METAVARS = {"ms": "MS", "s": "S", "px": "PX", "bytes": "BYTES"}


def _metavar(field: dataclasses.Field[Any], hint: Any) -> str:
    """A flag's value placeholder: its unit where that says enough, else its type."""
    return _METAVARS.get(unit(field)) or {int: "N", float: "X", Path: "PATH"}.get(hint, "TEXT")


def _argument(flag: Flag) -> dict[str, Any]:
    """argparse keyword arguments of ``flag``."""
    spec = spec_of(flag.field)
    assert spec is not None
    hint = _optional_inner(flag.hint)
    kwargs: dict[str, Any] = {
        "dest": flag.dest,
        "default": None,
        "help": help_text(flag.field, flag.default),
    }
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    kwargs["metavar"] = spec.metavar or _metavar(flag.field, args[0] if origin is tuple else hint)
    if hint is bool:
        kwargs["action"] = argparse.BooleanOptionalAction
        return kwargs
    if origin is typing.Literal:
        kwargs["choices"] = args
    elif origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        kwargs["action"] = "append"
        kwargs["type"] = args[0]
    elif origin is tuple:
        kwargs["nargs"] = len(args)
        kwargs["type"] = args[0]
    elif hint in (int, float, str, Path):
        kwargs["type"] = hint
    else:
        raise TypeError(f"no flag for {flag.path} of type {flag.hint}")
    if spec.choices is not None:
        kwargs["choices"] = spec.choices
    if "choices" in kwargs and spec.metavar is None:
        del kwargs["metavar"]  # argparse lists the choices instead
    return kwargs


def add_config_flags(parser: argparse.ArgumentParser, cls: type, base: Any | None = None) -> None:
    """A flag for every field of ``cls`` (and of its nested tables) that declares one, defaults
    shown from ``base`` (``cls()`` when None); a nested table's flags in a group named after its
    TOML table."""
    groups: dict[str, Any] = {"": parser}
    for item in walk(cls, base):
        if isinstance(item, Table):
            groups[item.path] = parser.add_argument_group(item.where, item.spec.help)
        else:
            groups[item.path.rpartition(".")[0]].add_argument(item.option, **_argument(item))


def flags(cls: type) -> list[Flag]:
    """The flags ``add_config_flags`` adds for ``cls``."""
    return [item for item in walk(cls) if isinstance(item, Flag)]


def _given(value: Any, flag: Flag) -> Any:
    spec = spec_of(flag.field)
    if spec is not None and spec.zero_is_none and value == 0:
        return None
    return tuple(value) if isinstance(value, list) else value


def _apply(config: Any, cls: type, args: argparse.Namespace, items: list[Flag | Table],
           path: str) -> Any:  # fmt: skip
    """``config`` (a ``cls``, or None for an unset optional table) with the given flags under
    ``path`` put in."""
    changes: dict[str, Any] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        dotted = f"{path}.{f.name}" if path else f.name
        flag = next((i for i in items if isinstance(i, Flag) and i.path == dotted), None)
        table = next((i for i in items if isinstance(i, Table) and i.path == dotted), None)
        if flag is not None:
            value = getattr(args, flag.dest)
            if value is not None:
                changes[f.name] = _given(value, flag)
                reason = problem(f, changes[f.name])
                if reason is not None:
                    raise ValueError(f"{flag.option}: {reason}")
        elif table is not None:
            current = getattr(config, f.name) if config is not None else default_of(f)
            inner = _optional_inner(hints[f.name])
            updated = _apply(current, inner, args, items, dotted)
            if updated is not current:
                changes[f.name] = updated
    if not changes:
        return config
    if config is None:
        return _start_table(cls, args, items, path, changes)
    return dataclasses.replace(config, **changes)


def _start_table(cls: type, args: argparse.Namespace, items: list[Flag | Table], path: str,
                 changes: dict[str, Any]) -> Any:  # fmt: skip
    """An optional table that neither the file nor the defaults set, started by its flags: only
    by the flag of the field its Spec names in ``rename`` first (``--on-device NAME``)."""
    table = next(i for i in items if isinstance(i, Table) and i.path == path)
    key = next(iter(table.spec.rename), None)
    if key is None or key not in changes:
        given = next(
            i.option
            for i in items
            if isinstance(i, Flag)
            and i.path.startswith(path + ".")
            and getattr(args, i.dest) is not None
        )
        needed = f"--{table.spec.rename[key]}, or " if key is not None else ""
        raise ValueError(f"{given} needs {needed}a table {table.where} in --config")
    return cls(**changes)


def apply_flags(config: T, args: argparse.Namespace) -> T:
    """``config`` with every flag ``add_config_flags(parser, type(config))`` added that was
    given on the command line put in (the dataclasses check the new values)."""
    cls = type(config)
    return _apply(config, cls, args, list(walk(cls)), "")
