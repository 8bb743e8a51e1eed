"""msgpack with the protocol's settings and bounds: plain values to bytes and back.

Encoding: ``use_bin_type=True`` (bytes travel as bin, str as str), floats as float64, maps in
insertion order, so equal messages give equal bytes. Decoding takes exactly one object
(trailing bytes are an error), strings as UTF-8 ``str``, map keys only str or bytes and each at
most once in a map (a duplicate is an error: two readers could otherwise see different values),
no ext types, and bounds every length: the message (``max_bytes``), a str
(``WIRE_MAX_STR_BYTES``), an array (``WIRE_MAX_ARRAY_LEN``), a map (``WIRE_MAX_MAP_LEN``), and
the values in the whole message (``WIRE_MAX_VALUES``: arrays and maps, each counted with its
elements or entries). The value count
is checked as each array or map completes, so a hostile message of tiny values stops after about
``WIRE_MAX_VALUES + WIRE_MAX_ARRAY_LEN`` Python objects (a few MB), not one per byte; the rest of
what a message can make is its own str and bin contents. (msgpack also refuses nesting deeper than
1023; the open arrays of such a chain may preallocate up to 1023 x WIRE_MAX_ARRAY_LEN slots.)
"""

from __future__ import annotations

from typing import Any

import msgpack

from .errors import MalformedMessage, MessageTooLarge
from .limits import WIRE_MAX_ARRAY_LEN, WIRE_MAX_MAP_LEN, WIRE_MAX_STR_BYTES, WIRE_MAX_VALUES


class _Refused(Exception):
    """Raised from a decoder hook to stop decoding."""


class TrailingBytes(MalformedMessage):
    """Bytes follow the message; ``leading`` is the complete object before them, so a server can
    still read the request id it should answer to."""

    def __init__(self, message: str, leading: Any) -> None:
        super().__init__(message)
        self.leading = leading


def pack(obj: Any, *, max_bytes: int, what: str) -> bytes:
    """msgpack bytes of a plain value; MessageTooLarge if over ``max_bytes``."""
    data: bytes = msgpack.packb(obj, use_bin_type=True)
    if len(data) > max_bytes:
        raise MessageTooLarge(what, len(data), max_bytes)
    return data


def unpack(data: bytes | bytearray | memoryview, *, max_bytes: int, what: str) -> Any:
    """The one msgpack object in ``data``; MessageTooLarge or MalformedMessage naming ``what``."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError(f"{what}: expected bytes, got {type(data).__name__}")
    size = memoryview(data).nbytes
    if size > max_bytes:
        raise MessageTooLarge(what, size, max_bytes)
    if size == 0:
        raise MalformedMessage(f"{what}: empty message")
    values_left = WIRE_MAX_VALUES

    def count_values(container: list[Any]) -> Any:
        nonlocal values_left
        values_left -= 1 + len(container)
        if values_left < 0:
            raise _Refused(f"more than {WIRE_MAX_VALUES} values in arrays and maps")
        return container

    def unique_map(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
        mapping = count_values(dict(pairs))
        if len(mapping) != len(pairs):
            raise _Refused("a map has the same key twice")
        return mapping

    def refuse_ext(code: int, payload: bytes) -> Any:
        raise _Refused(f"msgpack ext type {code} is not used by this protocol")

    try:
        return msgpack.unpackb(
            data,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_str_len=WIRE_MAX_STR_BYTES,
            max_bin_len=max_bytes,
            max_array_len=WIRE_MAX_ARRAY_LEN,
            max_map_len=WIRE_MAX_MAP_LEN,
            max_ext_len=0,
            ext_hook=refuse_ext,
            list_hook=count_values,
            object_pairs_hook=unique_map,
        )
    except msgpack.ExtraData as err:
        extra = len(err.extra)
        plural = "" if extra == 1 else "s"
        message = f"{what}: {extra} byte{plural} after the message"
        raise TrailingBytes(message, err.unpacked) from None
    except _Refused as err:
        raise MalformedMessage(f"{what}: {err}") from None
    except UnicodeDecodeError:
        raise MalformedMessage(f"{what}: a string is not valid UTF-8") from None
    except (ValueError, TypeError, msgpack.UnpackException) as err:
        raise MalformedMessage(f"{what}: {_explain(err)}") from None


def _explain(err: Exception) -> str:
    """A fixed phrase for msgpack's error (its own text names library internals)."""
    text = str(err)
    if "incomplete" in text:
        return "truncated, the msgpack object is incomplete"
    if "max_ext_len" in text:
        return "msgpack ext types are not used by this protocol"
    if "exceeds max_" in text:
        return "a string, binary, array or map is longer than this protocol allows"
    if "depth" in text.lower() or "recursion" in text.lower():
        return "nested too deeply"
    if "map key" in text:
        return "a map key is neither str nor bytes"
    return "not valid msgpack"
