"""edgeIS wire protocol, with no I/O: bytes in, typed messages out; typed messages in, bytes out.

gRPC-style request/reply over zenoh queries. A client encodes a request envelope
(``encode_request``) and sends it on ``keys.client_query_key(server, client, service, method)``;
the server
decodes the envelope (``decode_request``), then the body (``decode_request_body``), and answers
with ``encode_reply``, which the client reads with ``decode_reply`` and ``decode_reply_body``.
Servers publish ``Stats`` (``encode_stats``) on ``keys.server_stats_key``.

Every decoding error is a ``ProtocolError`` whose ``status`` is what a server replies with and
whose message says which field was wrong and why. Nothing here imports zenoh or asyncio.

Modules: ``errors`` (StatusCode, error tree), ``limits`` (version and bounds), ``keys`` (key
expressions), ``fields`` and ``geometry`` (field rules and wire forms), ``message`` (message base),
``messages`` (the messages), ``wire`` (msgpack settings), ``envelope`` (envelopes).
"""

from .envelope import (
    METHOD_HELLO,
    METHOD_INFER,
    SERVICE_SEGMENTATION,
    ReplyEnvelope,
    RequestEnvelope,
    decode_reply,
    decode_reply_body,
    decode_request,
    decode_request_body,
    decode_stats,
    encode_reply,
    encode_request,
    encode_stats,
    peek_request_id,
)
from .errors import (
    InvalidField,
    InvalidKey,
    MalformedMessage,
    MessageTooLarge,
    ProtocolError,
    RemoteError,
    StatusCode,
    UnknownMethod,
    VersionMismatch,
)
from .geometry import Box, Ring, TileClass
from .keys import (
    LIVELINESS_PATTERN,
    STATS_PATTERN,
    RequestKey,
    client_query_key,
    client_queryable_key,
    parse_query_key,
    parse_request_key,
    server_id_from_liveliness_key,
    server_id_from_stats_key,
    server_liveliness_key,
    server_query_key,
    server_queryable_key,
    server_stats_key,
    validate_name,
)
from .limits import MAX_MESSAGE_BYTES, PROTOCOL_VERSION
from .message import Message, decode_message, encode_message
from .messages import (
    Hello,
    HelloReply,
    ImagePayload,
    InferReply,
    InferRequest,
    Instance,
    Prior,
    RegionLayout,
    ServerTimings,
    Stats,
    full_frame_box,
    input_scale,
    input_size,
)

__all__ = [
    "LIVELINESS_PATTERN",
    "MAX_MESSAGE_BYTES",
    "METHOD_HELLO",
    "METHOD_INFER",
    "PROTOCOL_VERSION",
    "SERVICE_SEGMENTATION",
    "STATS_PATTERN",
    "Box",
    "Hello",
    "HelloReply",
    "ImagePayload",
    "InferReply",
    "InferRequest",
    "Instance",
    "InvalidField",
    "InvalidKey",
    "MalformedMessage",
    "Message",
    "MessageTooLarge",
    "Prior",
    "ProtocolError",
    "RegionLayout",
    "RemoteError",
    "ReplyEnvelope",
    "RequestEnvelope",
    "RequestKey",
    "Ring",
    "ServerTimings",
    "Stats",
    "StatusCode",
    "TileClass",
    "UnknownMethod",
    "VersionMismatch",
    "client_query_key",
    "client_queryable_key",
    "decode_message",
    "decode_reply",
    "decode_reply_body",
    "decode_request",
    "decode_request_body",
    "decode_stats",
    "encode_message",
    "encode_reply",
    "encode_request",
    "encode_stats",
    "full_frame_box",
    "input_scale",
    "input_size",
    "parse_query_key",
    "parse_request_key",
    "peek_request_id",
    "server_id_from_liveliness_key",
    "server_id_from_stats_key",
    "server_liveliness_key",
    "server_query_key",
    "server_queryable_key",
    "server_stats_key",
    "validate_name",
]
