"""Field kinds: how one message field is checked, normalised and put on the wire.

A message field is declared as ``Annotated[<type>, Wire("<wire key>", <kind>)]``. The kind's
``normalize`` runs when a message is built, whether by a caller or by the decoder, so a message
that exists is valid; ``to_wire`` / ``from_wire`` translate between the Python value and the plain
msgpack value (ints, floats, str, bytes, lists, maps).

Rules shared by every kind: an int is an ``int`` (numpy integers accepted and converted, ``bool``
refused); a float is an ``int`` or ``float`` (numpy scalars accepted), stored as a finite Python
``float``, NaN and inf refused; sequences become tuples. Kinds raise ``FieldError`` with a reason
and a path below the field; the owning message turns it into ``InvalidField``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidField
from .keys import NAME_RULE, is_valid_name


class FieldError(Exception):
    """Internal: a value is wrong; ``subpath`` locates it below the field, e.g. ``"[2].box"``."""

    def __init__(self, reason: str, subpath: str = "") -> None:
        super().__init__(reason)
        self.reason = reason
        self.subpath = subpath

    def under(self, prefix: str) -> FieldError:
        """The same error one level further down, e.g. ``under("[2]")``."""
        return FieldError(self.reason, prefix + self.subpath)


def type_name(value: object) -> str:
    """Short type name for error messages (``None`` for None)."""
    return "None" if value is None else type(value).__name__


def plural(count: int, noun: str) -> str:
    """``"1 byte"``, ``"2 bytes"``."""
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def a_or_an(noun: str) -> str:
    """``noun`` with its indefinite article: "a Prior", "an Instance"."""
    return f"an {noun}" if noun[:1] in "AEIOU" else f"a {noun}"


class Kind:
    """Base kind: subclasses override ``normalize`` and, where the wire form differs, the rest."""

    def normalize(self, value: Any) -> Any:
        """The canonical Python value of ``value``, or FieldError."""
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        """The plain msgpack value of a normalised ``value``."""
        return value

    def from_wire(self, raw: Any) -> Any:
        """A value ``normalize`` accepts, from the decoded msgpack value, or FieldError."""
        return raw


@dataclass(frozen=True)
class Wire:
    """Field annotation: ``key`` is the field's name on the wire, ``kind`` its rules."""

    key: str
    kind: Kind


class IntRange(Kind):
    """An int in ``lo..hi`` (inclusive)."""

    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi = lo, hi

    def normalize(self, value: Any) -> int:
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise FieldError(f"expected an int, got {type_name(value)}")
        number = int(value)
        if not self.lo <= number <= self.hi:
            raise FieldError(f"{number} is out of range {self.lo}..{self.hi}")
        return number


class Flag(Kind):
    """A bool (msgpack true / false)."""

    def normalize(self, value: Any) -> bool:
        if not isinstance(value, bool | np.bool_):
            raise FieldError(f"expected a bool, got {type_name(value)}")
        return bool(value)


class FloatRange(Kind):
    """A finite float in ``[lo, hi]``, or ``(lo, hi]`` with ``lo_open``; ``hi`` may be inf."""

    def __init__(self, lo: float, hi: float = math.inf, *, lo_open: bool = False) -> None:
        self.lo, self.hi, self.lo_open = lo, hi, lo_open

    def normalize(self, value: Any) -> float:
        if isinstance(value, bool | np.bool_) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise FieldError(f"expected a float, got {type_name(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise FieldError(f"must be finite, got {number}")
        low_ok = number > self.lo if self.lo_open else number >= self.lo
        if not (low_ok and number <= self.hi):
            raise FieldError(f"must be {self._bounds()}, got {number}")
        return number

    def _bounds(self) -> str:
        low = f"> {self.lo}" if self.lo_open else f">= {self.lo}"
        return low if math.isinf(self.hi) else f"{low} and <= {self.hi}"


class Text(Kind):
    """A str of ``min_chars..max_chars`` characters."""

    def __init__(self, min_chars: int, max_chars: int) -> None:
        self.min_chars, self.max_chars = min_chars, max_chars

    def normalize(self, value: Any) -> str:
        if not isinstance(value, str):
            raise FieldError(f"expected a str, got {type_name(value)}")
        if len(value) < self.min_chars:
            raise FieldError("must not be empty" if self.min_chars == 1 else "is too short")
        if len(value) > self.max_chars:
            raise FieldError(f"is {len(value)} characters, at most {self.max_chars} allowed")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise FieldError("is not encodable as UTF-8 (it has a lone surrogate)") from None
        return str(value)


class Name(Kind):
    """An id usable in a key expression (see ``keys.validate_name``)."""

    def normalize(self, value: Any) -> str:
        if not isinstance(value, str):
            raise FieldError(f"expected a str, got {type_name(value)}")
        if not is_valid_name(value):
            raise FieldError(f"{value[:80]!r} is not a valid name ({NAME_RULE})")
        return str(value)


TOKEN_RE = re.compile(r"[A-Za-z0-9_.+\-]{1,32}")
TOKEN_RULE = "1..32 characters of A-Z a-z 0-9 _ . + -"


class Token(Kind):
    """A codec or capability name; which ones exist is the server's business, not the wire's."""

    def normalize(self, value: Any) -> str:
        if not isinstance(value, str):
            raise FieldError(f"expected a str, got {type_name(value)}")
        if TOKEN_RE.fullmatch(value) is None:
            raise FieldError(f"{value[:80]!r} is not a valid name ({TOKEN_RULE})")
        return str(value)


class Blob(Kind):
    """Bytes of ``min_len..max_len`` bytes (bytearray and memoryview accepted and copied)."""

    def __init__(self, min_len: int, max_len: int) -> None:
        self.min_len, self.max_len = min_len, max_len

    def normalize(self, value: Any) -> bytes:
        if not isinstance(value, bytes | bytearray | memoryview):
            raise FieldError(f"expected bytes, got {type_name(value)}")
        data = bytes(value)
        if not self.min_len <= len(data) <= self.max_len:
            raise FieldError(
                f"is {plural(len(data), 'byte')}, needs {self.min_len}..{self.max_len}"
            )
        return data


class TupleOf(Kind):
    """A tuple of at most ``max_items`` values of ``item`` (list or tuple accepted); wire: array."""

    def __init__(self, item: Kind, max_items: int) -> None:
        self.item, self.max_items = item, max_items

    def normalize(self, value: Any) -> tuple[Any, ...]:
        if not isinstance(value, tuple | list):
            raise FieldError(f"expected a sequence, got {type_name(value)}")
        self.check_count(len(value))
        return tuple(_each(self.item.normalize, value))

    def check_count(self, count: int) -> None:
        if count > self.max_items:
            raise FieldError(f"has {count} items, at most {self.max_items} allowed")

    def to_wire(self, value: tuple[Any, ...]) -> list[Any]:
        return [self.item.to_wire(item) for item in value]

    def from_wire(self, raw: Any) -> list[Any]:
        if not isinstance(raw, list):
            raise FieldError(f"expected an array, got {type_name(raw)}")
        self.check_count(len(raw))
        return _each(self.item.from_wire, raw)


def _each(convert: Callable[[Any], Any], items: list[Any] | tuple[Any, ...]) -> list[Any]:
    """``convert`` applied to each item; a FieldError gets the item's index in its path."""
    out = []
    for index, item in enumerate(items):
        try:
            out.append(convert(item))
        except FieldError as err:
            raise err.under(f"[{index}]") from None
    return out


class MessageOf(Kind):
    """A nested message of class ``message_type``; wire: its map."""

    def __init__(self, message_type: type) -> None:
        self.message_type = message_type

    def normalize(self, value: Any) -> Any:
        if not isinstance(value, self.message_type):
            raise FieldError(
                f"expected {a_or_an(self.message_type.__name__)}, got {type_name(value)}"
            )
        return value

    def to_wire(self, value: Any) -> Any:
        return value.to_wire()

    def from_wire(self, raw: Any) -> Any:
        if not isinstance(raw, dict):
            raise FieldError(f"expected a map, got {type_name(raw)}")
        try:
            return self.message_type.from_wire(raw)
        except InvalidField as err:
            raise FieldError(err.reason, f".{err.field}" if err.field else "") from None


class OptionalOf(Kind):
    """``item`` or None; wire: nil for None."""

    def __init__(self, item: Kind) -> None:
        self.item = item

    def normalize(self, value: Any) -> Any:
        return None if value is None else self.item.normalize(value)

    def to_wire(self, value: Any) -> Any:
        return None if value is None else self.item.to_wire(value)

    def from_wire(self, raw: Any) -> Any:
        return None if raw is None else self.item.from_wire(raw)
