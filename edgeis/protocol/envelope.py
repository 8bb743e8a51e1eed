"""Request, reply and stats envelopes: the versioned msgpack maps that carry a message.

Wire form (keys in this order)::

    request  {"v": version, "svc": service, "m": method, "id": request_id, "to": timeout_ms,
              "b": body}
    reply    {"v": version, "id": request_id, "st": status, "d": detail, "b": body or nil}
    stats    {"v": version, "b": Stats body}

request_id: uint64 chosen by the client, echoed in the reply. timeout_ms: the deadline relative to
receipt, as gRPC's ``grpc-timeout``: finite, in (0, 600000]; the server starts the clock when the
request arrives. status: a StatusCode number; an OK reply carries a body, any other carries nil and
says why in ``detail`` (at most MAX_DETAIL_CHARS; ``encode_reply`` cuts longer ones).

The service and method also appear in the query's key expression (``keys``); the envelope carries
them too so the bytes are self-describing. Decoding checks the version before anything else, so a
peer of another version gets VERSION_MISMATCH however the rest of its envelope looks, and a
request's errors carry its ``request_id`` whenever it could be read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgpack

from .errors import (
    InvalidField,
    MalformedMessage,
    ProtocolError,
    RemoteError,
    StatusCode,
    UnknownMethod,
    VersionMismatch,
)
from .fields import FieldError, FloatRange, IntRange, Kind, Text, a_or_an, type_name
from .limits import (
    MAX_DETAIL_CHARS,
    MAX_MESSAGE_BYTES,
    MAX_TIMEOUT_MS,
    MAX_U64,
    PROTOCOL_VERSION,
    WIRE_MAX_MAP_LEN,
)
from .messages import Hello, HelloReply, InferReply, InferRequest, Stats
from .wire import TrailingBytes, pack, unpack

SERVICE_SEGMENTATION = "edgeis.Segmentation"
METHOD_HELLO = "Hello"
METHOD_INFER = "Infer"

_METHODS: dict[
    tuple[str, str], tuple[type[Hello | InferRequest], type[HelloReply | InferReply]]
] = {
    (SERVICE_SEGMENTATION, METHOD_HELLO): (Hello, HelloReply),
    (SERVICE_SEGMENTATION, METHOD_INFER): (InferRequest, InferReply),
}
_SERVICES = {service for service, _ in _METHODS}

_VERSION = IntRange(0, MAX_U64)
_REQUEST_ID = IntRange(0, MAX_U64)
_METHOD_NAME = Text(1, 64)
_TIMEOUT_MS = FloatRange(0.0, MAX_TIMEOUT_MS, lo_open=True)
_STATUS = IntRange(0, 2**31 - 1)
_DETAIL = Text(0, MAX_DETAIL_CHARS)


@dataclass(frozen=True)
class RequestEnvelope:
    """A decoded request; ``body`` is the raw msgpack map, checked by ``decode_request_body``."""

    version: int
    service: str
    method: str
    request_id: int
    timeout_ms: float
    body: Any


@dataclass(frozen=True)
class ReplyEnvelope:
    """A decoded reply; ``body`` is the raw msgpack map, None unless OK; see decode_reply_body."""

    version: int
    request_id: int
    status: StatusCode
    detail: str
    body: Any


def encode_request(
    *,
    service: str,
    method: str,
    request_id: int,
    timeout_ms: float,
    message: Hello | InferRequest,
    max_bytes: int = MAX_MESSAGE_BYTES,
) -> bytes:
    """A request envelope carrying ``message``; MessageTooLarge if over ``max_bytes``."""
    what = "RequestEnvelope"
    service = _checked(what, "service", _METHOD_NAME, service)
    method = _checked(what, "method", _METHOD_NAME, method)
    request_type, _ = _method_types(service, method)
    if not isinstance(message, request_type):
        reason = (
            f"{service}/{method} takes {a_or_an(request_type.__name__)}, got {type_name(message)}"
        )
        raise InvalidField(what, "message", reason)
    wire = {
        "v": PROTOCOL_VERSION,
        "svc": service,
        "m": method,
        "id": _checked(what, "request_id", _REQUEST_ID, request_id),
        "to": _checked(what, "timeout_ms", _TIMEOUT_MS, timeout_ms),
        "b": message.to_wire(),
    }
    return pack(wire, max_bytes=max_bytes, what="request")


def decode_request(data: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> RequestEnvelope:
    """The envelope of a request, its body left raw (see ``decode_request_body``).

    Raises MessageTooLarge, MalformedMessage, VersionMismatch, InvalidField (an envelope field) or
    UnknownMethod; the error's ``request_id`` is set when the id could be read.
    """
    what = "RequestEnvelope"
    raw = _envelope_map(data, max_bytes, what, "request")
    request_id = _peek_request_id(raw)
    try:
        version = _version(raw, what)
        request_id = _field(raw, what, "request_id", "id", _REQUEST_ID)
        service = _field(raw, what, "service", "svc", _METHOD_NAME)
        method = _field(raw, what, "method", "m", _METHOD_NAME)
        _method_types(service, method)
        timeout_ms = _field(raw, what, "timeout_ms", "to", _TIMEOUT_MS)
        body = _body(raw, what)
    except ProtocolError as err:
        err.request_id = request_id
        raise
    return RequestEnvelope(version, service, method, request_id, timeout_ms, body)


def peek_request_id(data: bytes | bytearray | memoryview, *, max_entries: int = 8) -> int | None:
    """The request id of a request envelope read from its first entries only, None when it
    cannot be read; for answering requests refused unread (too large, a flood). Reads at most
    ``max_entries`` of the envelope's map entries and never its body."""
    unpacker = msgpack.Unpacker(
        raw=False, strict_map_key=True, max_buffer_size=max(len(data), 1), max_ext_len=0,
        max_str_len=256, max_bin_len=len(data), max_array_len=0, max_map_len=WIRE_MAX_MAP_LEN,
    )  # fmt: skip
    try:
        unpacker.feed(data)
        entries = unpacker.read_map_header()
        for _ in range(min(entries, max_entries)):
            key = unpacker.unpack()
            if key == "id":
                return _peek_request_id({"id": unpacker.unpack()})
            if key == "b":
                return None  # the body comes last: no id before it
            unpacker.skip()
    except (ValueError, TypeError, msgpack.UnpackException, msgpack.OutOfData):
        return None
    return None


def decode_request_body(envelope: RequestEnvelope) -> Hello | InferRequest:
    """The validated message of a decoded request; MalformedMessage or InvalidField if bad."""
    try:
        request_type, _ = _method_types(envelope.service, envelope.method)
        return request_type.from_wire(envelope.body)
    except ProtocolError as err:
        err.request_id = envelope.request_id
        raise


def encode_reply(
    *,
    request_id: int,
    status: StatusCode,
    detail: str = "",
    message: HelloReply | InferReply | None = None,
    max_bytes: int = MAX_MESSAGE_BYTES,
) -> bytes:
    """A reply envelope: status OK with ``message``, or an error status with ``detail`` only.

    A detail longer than MAX_DETAIL_CHARS is cut to that length (ending in "...") and characters
    UTF-8 cannot encode become "?", so an error reply can always be sent.
    """
    what = "ReplyEnvelope"
    code = _status_code(_checked(what, "status", _STATUS, status), what)
    if not isinstance(detail, str):
        raise InvalidField(what, "detail", f"expected a str, got {type_name(detail)}")
    if len(detail) > MAX_DETAIL_CHARS:
        detail = detail[: MAX_DETAIL_CHARS - 3] + "..."
    detail = detail.encode("utf-8", "replace").decode("utf-8")
    if code == StatusCode.OK and not isinstance(message, HelloReply | InferReply):
        reason = f"an OK reply carries a HelloReply or InferReply, got {type_name(message)}"
        raise InvalidField(what, "message", reason)
    if code != StatusCode.OK and message is not None:
        raise InvalidField(what, "message", f"a reply with status {code.name} carries no message")
    wire = {
        "v": PROTOCOL_VERSION,
        "id": _checked(what, "request_id", _REQUEST_ID, request_id),
        "st": int(code),
        "d": detail,
        "b": None if message is None else message.to_wire(),
    }
    return pack(wire, max_bytes=max_bytes, what="reply")


def decode_reply(data: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> ReplyEnvelope:
    """The envelope of a reply, its body left raw (see ``decode_reply_body``)."""
    what = "ReplyEnvelope"
    raw = _envelope_map(data, max_bytes, what, "reply")
    request_id = _peek_request_id(raw)
    try:
        version = _version(raw, what)
        request_id = _field(raw, what, "request_id", "id", _REQUEST_ID)
        status = _status_code(_field(raw, what, "status", "st", _STATUS), what)
        detail = _field(raw, what, "detail", "d", _DETAIL)
        body = _body(raw, what)
    except ProtocolError as err:
        err.request_id = request_id
        raise
    return ReplyEnvelope(version, request_id, status, detail, body)


def decode_reply_body(
    envelope: ReplyEnvelope, message_type: type[HelloReply] | type[InferReply]
) -> HelloReply | InferReply:
    """The validated message of an OK reply; RemoteError carrying the status if it is not OK."""
    if envelope.status != StatusCode.OK:
        raise RemoteError(envelope.status, envelope.detail, request_id=envelope.request_id)
    if message_type not in (HelloReply, InferReply):
        raise TypeError(f"message_type must be HelloReply or InferReply, got {message_type!r}")
    try:
        if envelope.body is None:
            raise MalformedMessage("ReplyEnvelope: an OK reply has no body")
        return message_type.from_wire(envelope.body)
    except ProtocolError as err:
        err.request_id = envelope.request_id
        raise


def encode_stats(stats: Stats, *, max_bytes: int = MAX_MESSAGE_BYTES) -> bytes:
    """A stats envelope carrying ``stats``."""
    if not isinstance(stats, Stats):
        raise InvalidField("StatsEnvelope", "stats", f"expected a Stats, got {type_name(stats)}")
    return pack({"v": PROTOCOL_VERSION, "b": stats.to_wire()}, max_bytes=max_bytes, what="stats")


def decode_stats(data: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> Stats:
    """The Stats in a stats envelope, validated."""
    what = "StatsEnvelope"
    raw = _envelope_map(data, max_bytes, what, "stats")
    _version(raw, what)
    return Stats.from_wire(_body(raw, what))


def _envelope_map(data: bytes, max_bytes: int, what: str, size_what: str) -> dict[str, Any]:
    try:
        raw = unpack(data, max_bytes=max_bytes, what=size_what)
    except TrailingBytes as err:  # the envelope itself was whole: answer to its id
        if isinstance(err.leading, dict):
            err.request_id = _peek_request_id(err.leading)
        raise
    if not isinstance(raw, dict):
        raise MalformedMessage(f"{what}: expected a map, got {type_name(raw)}")
    return raw


def _version(raw: dict[str, Any], what: str) -> int:
    version: int = _field(raw, what, "version", "v", _VERSION)
    if version != PROTOCOL_VERSION:
        raise VersionMismatch(what, version, PROTOCOL_VERSION)
    return version


def _peek_request_id(raw: dict[str, Any]) -> int | None:
    """The request id if the envelope has a valid one, else None (for addressing error replies)."""
    try:
        return int(_REQUEST_ID.normalize(raw.get("id")))
    except FieldError:
        return None


def _field(raw: dict[str, Any], what: str, name: str, key: str, kind: Kind) -> Any:
    if key not in raw:
        raise InvalidField(what, name, f"missing (wire key {key!r})")
    return _checked(what, name, kind, raw[key])


def _checked(what: str, name: str, kind: Kind, value: Any) -> Any:
    try:
        return kind.normalize(value)
    except FieldError as err:
        raise InvalidField(what, name + err.subpath, err.reason) from None


def _body(raw: dict[str, Any], what: str) -> Any:
    if "b" not in raw:
        raise InvalidField(what, "body", "missing (wire key 'b')")
    return raw["b"]


def _status_code(value: int, what: str) -> StatusCode:
    try:
        return StatusCode(value)
    except ValueError:
        raise InvalidField(what, "status", f"unknown status code {value}") from None


def _method_types(
    service: str, method: str
) -> tuple[type[Hello | InferRequest], type[HelloReply | InferReply]]:
    types = _METHODS.get((service, method))
    if types is None:
        raise UnknownMethod(service, method, service_known=service in _SERVICES)
    return types
