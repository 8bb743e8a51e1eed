"""What a config field means, declared once beside it: help, unit, choices, bounds, its flag.

A config dataclass declares each tunable with ``setting()``::

    max_batch: int = setting(4, help="most requests per model call", min=1, max=MAX_BATCH)

and calls ``check_settings(self)`` in ``__post_init__``. Everything else is derived from that
one declaration: the TOML loader (``edgeis.configfile``) checks a file's value against the same
bounds before it builds the dataclass, the command-line flags (``edgeis.configflags``) take their
name, type, choices, help and default from it, and ``python -m edgeis.configdoc`` writes the
reference from it. A value out of bounds gets the same words from every path::

    max_batch must be 1..4096, got 0

Cross-field rules (``max_size`` not below ``min_size``) stay in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

METADATA_KEY = "edgeis"

_UNITS = (("_per_s", "1/s"), ("_ms", "ms"), ("_s", "s"), ("_px", "px"), ("_bytes", "bytes"))


@dataclass(frozen=True, kw_only=True)
class Spec:
    """One field's declaration.

    help: what the value is, for --help and the reference. unit: what it is counted in (by
    default the unit its name's suffix states: ``_ms``, ``_s``, ``_px``, ``_bytes``, ``_per_s``).
    choices: the values allowed. min / max: inclusive bounds; above: exclusive lower bound.
    zero_is_none: 0 means unset (TOML has no null), e.g. a rate limit turned off. default_words:
    the default in words, for --help and the reference, where the value says little (what None
    means: "the checkpoint's"; a computed default). flag: the command-line flag
    without its dashes ("" = the field's name in kebab case; None = no flag of its own). For a
    field holding a nested table, ``flag`` is the prefix of the table's flags and ``rename`` maps
    a field of that table to a flag name of its own. metavar: the flag's value placeholder.
    """

    help: str
    unit: str | None = None
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None
    above: float | None = None
    zero_is_none: bool = False
    default_words: str | None = None
    flag: str | None = ""
    rename: Mapping[str, str] = dataclasses.field(default_factory=dict)
    metavar: str | None = None


def setting(
    default: Any = dataclasses.MISSING,
    *,
    factory: Any = dataclasses.MISSING,
    help: str,
    **spec: Any,
) -> Any:
    """A dataclass field with its ``Spec`` (keyword arguments as ``Spec``'s) in its metadata;
    ``factory`` for a mutable or computed default."""
    metadata = {METADATA_KEY: Spec(help=help, **spec)}
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def spec_of(field: dataclasses.Field[Any]) -> Spec | None:
    """The ``Spec`` declared for ``field`` (None for a plain field)."""
    return field.metadata.get(METADATA_KEY)


def unit_of(name: str) -> str:
    """The unit a field's name states by its suffix ("" when it states none)."""
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "")


def unit(field: dataclasses.Field[Any]) -> str:
    """The unit of ``field``: its Spec's, else the one its name states."""
    spec = spec_of(field)
    if spec is not None and spec.unit is not None:
        return spec.unit
    return unit_of(field.name)


def default_of(field: dataclasses.Field[Any]) -> Any:
    """The default value of ``field`` (its factory's product); KeyError when it has none."""
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    raise KeyError(f"{field.name} has no default")


def field_named(cls: type, name: str) -> dataclasses.Field[Any]:
    """Field ``name`` of dataclass ``cls``."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def _number(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def bounds_text(spec: Spec) -> str:
    """The bounds of ``spec`` in words ("1..4096", ">= 0", "> 0"; "" when unbounded)."""
    if spec.min is not None and spec.max is not None:
        return f"{_number(spec.min)}..{_number(spec.max)}"
    parts = []
    if spec.above is not None:
        parts.append(f"> {_number(spec.above)}")
    if spec.min is not None:
        parts.append(f">= {_number(spec.min)}")
    if spec.max is not None:
        parts.append(f"<= {_number(spec.max)}")
    return " and ".join(parts)


def problem(field: dataclasses.Field[Any], value: Any) -> str | None:
    """Why ``value`` does not suit ``field`` ("max_batch must be 1..4096, got 0"), or None.

    None (unset) always suits. Types are the TOML loader's and the flags' business (which also
    read 0 as None where it means unset); this checks choices and bounds.
    """
    spec = spec_of(field)
    if spec is None or value is None:
        return None
    name = field.name
    if spec.choices is not None and value not in spec.choices:
        known = ", ".join(repr(c) for c in spec.choices)
        return f"{name} must be one of {known}, got {value!r}"
    if not isinstance(value, int | float) or isinstance(value, bool):
        return None
    low_ok = spec.min is None or value >= spec.min
    high_ok = spec.max is None or value <= spec.max
    above_ok = spec.above is None or value > spec.above
    if low_ok and high_ok and above_ok and not math.isnan(value):
        return None
    return f"{name} must be {bounds_text(spec)}, got {value}"


def check_settings(config: Any) -> None:
    """ValueError naming the first field of the dataclass instance ``config`` whose value breaks
    its declared choices or bounds (call it first in ``__post_init__``)."""
    for f in dataclasses.fields(config):
        reason = problem(f, getattr(config, f.name))
        if reason is not None:
            raise ValueError(reason)


def help_text(field: dataclasses.Field[Any], value: Any = dataclasses.MISSING) -> str:
    """``field``'s help with its default (or ``value``), as --help shows it ("most requests per
    model call (default: 4)"); ``%`` doubled for argparse."""
    spec = spec_of(field)
    if spec is None:
        raise KeyError(f"{field.name} has no setting()")
    return f"{spec.help} {default_text_of(field, value)}".replace("%", "%%")


def default_text_of(field: dataclasses.Field[Any], value: Any = dataclasses.MISSING) -> str:
    """``"(default: 4 ms)"``: the field's default (or ``value``) in words (what None means,
    where declared)."""
    spec = spec_of(field)
    value = default_of(field) if value is dataclasses.MISSING else value
    if spec is not None and spec.default_words is not None:
        return f"(default: {spec.default_words})"
    if value is None:
        shown = "none"
    elif isinstance(value, bool):
        shown = "on" if value else "off"
    elif isinstance(value, tuple):
        shown = ",".join(str(v) for v in value) if value else "none"
    else:
        shown = str(value)
    in_unit = unit(field) if value is not None and not isinstance(value, bool | str) else ""
    return f"(default: {shown}{' ' + in_unit if in_unit else ''})"


def default_text(cls: type, name: str) -> str:
    """``default_text_of`` field ``name`` of dataclass ``cls``."""
    return default_text_of(field_named(cls, name))
