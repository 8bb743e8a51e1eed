"""Request, reply and stats envelopes: round trips and every rejection, with status codes."""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
import pytest

from edgeis.protocol import (
    MAX_MESSAGE_BYTES,
    METHOD_HELLO,
    METHOD_INFER,
    PROTOCOL_VERSION,
    SERVICE_SEGMENTATION,
    Hello,
    HelloReply,
    ImagePayload,
    InferReply,
    InferRequest,
    Instance,
    InvalidField,
    MalformedMessage,
    MessageTooLarge,
    Prior,
    ProtocolError,
    RemoteError,
    ReplyEnvelope,
    RequestEnvelope,
    ServerTimings,
    Stats,
    StatusCode,
    UnknownMethod,
    VersionMismatch,
    decode_reply,
    decode_reply_body,
    decode_request,
    decode_request_body,
    decode_stats,
    encode_reply,
    encode_request,
    encode_stats,
)

HELLO = Hello(
    client_id="phone-1", fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480, fps=30.0
)
INFER = InferRequest(
    client_id="phone-1",
    frame_id=9,
    capture_time_s=0.3,
    image=ImagePayload(codec="jpeg", width=640, height=480, data=b"\xff\xd8\xff"),
)
HELLO_REPLY = HelloReply(
    server_id="edge-a",
    model_name="oracle",
    class_names=("box", "cylinder"),
    max_request_bytes=MAX_MESSAGE_BYTES,
    max_batch=4,
    max_image_width=1280,
    max_image_height=720,
    codecs=("jpeg",),
)
INFER_REPLY = InferReply(
    frame_id=9,
    server_id="edge-a",
    instances=(
        Instance(
            class_id=2,
            score=0.9,
            box=(1.0, 2.0, 11.0, 12.0),
            rings=(np.array([[1, 2], [10, 2], [10, 11]]),),
        ),
    ),
    timings=ServerTimings(queued_ms=0.1, decode_ms=1.0, model_ms=20.0, encode_ms=0.2, batch_size=1),
)
STATS = Stats(
    server_id="edge-a",
    time_s=5.0,
    queue_depth=0,
    queue_capacity=16,
    in_flight=1,
    requests_total=10,
    errors_total=0,
    batches_total=9,
    mean_batch_size=1.1,
    model_ms_p50=20.0,
    clients=1,
)


def request_bytes(message: Hello | InferRequest = INFER, **overrides: Any) -> bytes:
    method = METHOD_HELLO if isinstance(message, Hello) else METHOD_INFER
    args: dict[str, Any] = dict(
        service=SERVICE_SEGMENTATION, method=method, request_id=42, timeout_ms=250.0
    )
    return encode_request(**{**args, **overrides}, message=message)


def request_wire(**changes: Any) -> bytes:
    """A valid Infer request envelope with keys changed (a value of ... deletes the key)."""
    wire = msgpack.unpackb(request_bytes())
    for key, value in changes.items():
        if value is ...:
            del wire[key]
        else:
            wire[key] = value
    return msgpack.packb(wire, use_bin_type=True)


def reply_wire(**changes: Any) -> bytes:
    wire = msgpack.unpackb(encode_reply(request_id=42, status=StatusCode.OK, message=INFER_REPLY))
    for key, value in changes.items():
        if value is ...:
            del wire[key]
        else:
            wire[key] = value
    return msgpack.packb(wire, use_bin_type=True)


# Round trips.


@pytest.mark.parametrize("message", [HELLO, INFER], ids=["Hello", "Infer"])
def test_request_round_trip(message: Hello | InferRequest) -> None:
    envelope = decode_request(request_bytes(message))
    method = METHOD_HELLO if message is HELLO else METHOD_INFER
    assert envelope == RequestEnvelope(
        version=PROTOCOL_VERSION,
        service=SERVICE_SEGMENTATION,
        method=method,
        request_id=42,
        timeout_ms=250.0,
        body=message.to_wire(),
    )
    assert decode_request_body(envelope) == message


@pytest.mark.parametrize(
    ("message", "message_type"), [(HELLO_REPLY, HelloReply), (INFER_REPLY, InferReply)]
)
def test_ok_reply_round_trip(message: HelloReply | InferReply, message_type: type) -> None:
    envelope = decode_reply(
        encode_reply(request_id=2**64 - 1, status=StatusCode.OK, message=message)
    )
    assert envelope.request_id == 2**64 - 1
    assert (envelope.status, envelope.detail, envelope.version) == (StatusCode.OK, "", 1)
    assert decode_reply_body(envelope, message_type) == message


def test_error_reply_round_trip_raises_remote_error_with_its_status() -> None:
    data = encode_reply(request_id=7, status=StatusCode.RESOURCE_EXHAUSTED, detail="queue full")
    envelope = decode_reply(data)
    assert envelope == ReplyEnvelope(1, 7, StatusCode.RESOURCE_EXHAUSTED, "queue full", None)
    assert isinstance(envelope.status, StatusCode)
    with pytest.raises(RemoteError) as caught:
        decode_reply_body(envelope, InferReply)
    err = caught.value
    assert (err.status, err.detail, err.request_id) == (
        StatusCode.RESOURCE_EXHAUSTED,
        "queue full",
        7,
    )
    assert str(err) == "server replied RESOURCE_EXHAUSTED: queue full"


def test_stats_round_trip_carries_the_version() -> None:
    data = encode_stats(STATS)
    assert msgpack.unpackb(data)["v"] == PROTOCOL_VERSION
    assert decode_stats(data) == STATS


def test_envelope_wire_keys_are_the_documented_ones() -> None:
    assert list(msgpack.unpackb(request_bytes())) == ["v", "svc", "m", "id", "to", "b"]
    assert list(msgpack.unpackb(reply_wire())) == ["v", "id", "st", "d", "b"]
    assert list(msgpack.unpackb(encode_stats(STATS))) == ["v", "b"]


def test_int_timeout_is_accepted_as_float() -> None:
    envelope = decode_request(request_wire(to=100))
    assert envelope.timeout_ms == 100.0 and type(envelope.timeout_ms) is float


def test_status_codes_use_grpc_numbers() -> None:
    assert {code.name: int(code) for code in StatusCode} == {
        "OK": 0,
        "INVALID_ARGUMENT": 3,
        "DEADLINE_EXCEEDED": 4,
        "RESOURCE_EXHAUSTED": 8,
        "UNIMPLEMENTED": 12,
        "INTERNAL": 13,
        "UNAVAILABLE": 14,
        "VERSION_MISMATCH": 17,
    }


def test_bytes_like_inputs_are_accepted_and_other_types_are_a_programming_error() -> None:
    data = request_bytes()
    assert (
        decode_request(bytearray(data)) == decode_request(memoryview(data)) == decode_request(data)
    )
    with pytest.raises(TypeError):
        decode_request(data.hex())  # type: ignore[arg-type]


# Byte-level rejections.


def test_every_truncation_is_malformed() -> None:
    data = request_bytes()
    with pytest.raises(MalformedMessage, match=r"^request: empty message$"):
        decode_request(b"")
    for end in range(1, len(data)):
        with pytest.raises(MalformedMessage) as caught:
            decode_request(data[:end])
        assert str(caught.value) == "request: truncated, the msgpack object is incomplete"
        assert caught.value.status == StatusCode.INVALID_ARGUMENT


@pytest.mark.parametrize(("extra", "words"), [(b"\x00", "1 byte"), (b"\x90\x90", "2 bytes")])
def test_trailing_bytes_are_malformed(extra: bytes, words: str) -> None:
    with pytest.raises(MalformedMessage, match=rf"^request: {words} after the message$"):
        decode_request(request_bytes() + extra)
    with pytest.raises(MalformedMessage, match=rf"^reply: {words} after the message$"):
        decode_reply(reply_wire() + extra)


def test_oversize_messages_are_resource_exhausted() -> None:
    data = request_bytes()
    assert decode_request(data, max_bytes=len(data))
    with pytest.raises(MessageTooLarge) as caught:
        decode_request(data, max_bytes=len(data) - 1)
    err = caught.value
    assert err.status == StatusCode.RESOURCE_EXHAUSTED
    assert (err.size, err.limit) == (len(data), len(data) - 1)
    assert str(err) == f"request is {len(data)} bytes, the limit is {len(data) - 1} bytes"
    with pytest.raises(MessageTooLarge, match=r"^reply is "):
        decode_reply(reply_wire(), max_bytes=10)
    with pytest.raises(MessageTooLarge, match=r"^stats is "):
        decode_stats(encode_stats(STATS), max_bytes=10)


def test_the_default_limit_applies_and_encoders_refuse_to_exceed_it() -> None:
    big = ImagePayload(codec="raw", width=8, height=8, data=b"\x00" * MAX_MESSAGE_BYTES)
    message = InferRequest(client_id="c", frame_id=0, capture_time_s=0.0, image=big)
    with pytest.raises(
        MessageTooLarge, match=r"^request is \d+ bytes, the limit is 8388608 bytes$"
    ):
        request_bytes(message)
    data = request_bytes(message, max_bytes=2 * MAX_MESSAGE_BYTES)
    with pytest.raises(MessageTooLarge):
        decode_request(data)
    with pytest.raises(MessageTooLarge, match=r"^reply is "):
        encode_reply(request_id=1, status=StatusCode.OK, message=INFER_REPLY, max_bytes=20)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (msgpack.packb([1, 2]), "RequestEnvelope: expected a map, got list"),
        (msgpack.packb("hi"), "RequestEnvelope: expected a map, got str"),
        (msgpack.packb(None), "RequestEnvelope: expected a map, got None"),
        (b"\xc1", "request: not valid msgpack"),
        (msgpack.packb({1: 2}), "request: a map key is neither str nor bytes"),
        (b"\xa2\xff\xfe", "request: a string is not valid UTF-8"),
        (b"\xd4\x01\x00", "request: msgpack ext types are not used by this protocol"),
        (b"\xc7\x00\x05", "request: msgpack ext type 5 is not used by this protocol"),
        (b"\xd6\xff\x00\x00\x00\x00", "request: msgpack ext types are not used by this protocol"),
        (b"\x91" * 5000 + b"\x90", "request: not valid msgpack"),
        (msgpack.packb([0] * 4097), "request: a string, binary, array or map is longer than"),
        (msgpack.packb({str(i): 0 for i in range(65)}), "request: a string, binary, array or map"),
        (msgpack.packb("x" * 70000), "request: a string, binary, array or map is longer"),
        (msgpack.packb([[{}] * 4096] * 16), "request: more than 65536 values in arrays and maps"),
        (msgpack.packb([[0] * 4096] * 16), "request: more than 65536 values in arrays and maps"),
    ],
    ids=lambda value: value[:12].hex() if isinstance(value, bytes) else None,
)
def test_bytes_that_are_not_one_bounded_msgpack_map_are_malformed(
    data: bytes, message: str
) -> None:
    with pytest.raises(MalformedMessage) as caught:
        decode_request(data)
    assert str(caught.value).startswith(message), str(caught.value)
    assert caught.value.status == StatusCode.INVALID_ARGUMENT
    assert caught.value.request_id is None
    assert "msgpack." not in str(caught.value) and "Error" not in str(caught.value)


def test_a_map_with_a_key_twice_is_malformed() -> None:
    # fixmap of 2 entries, both "id": a reader taking the first would see 1, the last 2
    data = b"\x82\xa2id\x01\xa2id\x02"
    with pytest.raises(MalformedMessage, match="the same key twice"):
        decode_request(data)
    nested = msgpack.packb({"v": 1, "b": 0})[:-1] + b"\x82\xa1x\x01\xa1x\x02"
    with pytest.raises(MalformedMessage, match="the same key twice"):
        decode_request(nested)


def test_trailing_bytes_keep_the_request_id_of_the_whole_envelope() -> None:
    with pytest.raises(MalformedMessage, match="3 bytes after the message") as caught:
        decode_request(request_wire() + b"xyz")
    assert caught.value.request_id == 42


# Envelope field rejections.


def test_a_wrong_version_is_version_mismatch_whatever_else_the_envelope_holds() -> None:
    with pytest.raises(VersionMismatch) as caught:
        decode_request(request_wire(v=2))
    err = caught.value
    assert err.status == StatusCode.VERSION_MISMATCH
    assert (err.peer_version, err.request_id) == (2, 42)
    assert str(err) == "RequestEnvelope: protocol version 2, this peer speaks version 1"
    with pytest.raises(VersionMismatch):
        decode_request(msgpack.packb({"v": 0, "entirely": "different"}))
    with pytest.raises(VersionMismatch, match=r"^ReplyEnvelope: protocol version 3,"):
        decode_reply(reply_wire(v=3))
    stats = msgpack.unpackb(encode_stats(STATS))
    with pytest.raises(VersionMismatch, match=r"^StatsEnvelope: protocol version 9,"):
        decode_stats(msgpack.packb({**stats, "v": 9}))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"v": ...}, "RequestEnvelope.version: missing (wire key 'v')"),
        ({"v": "1"}, "RequestEnvelope.version: expected an int, got str"),
        ({"v": True}, "RequestEnvelope.version: expected an int, got bool"),
        ({"v": 1.0}, "RequestEnvelope.version: expected an int, got float"),
        ({"id": ...}, "RequestEnvelope.request_id: missing (wire key 'id')"),
        ({"id": -1}, "RequestEnvelope.request_id: -1 is out of range 0..18446744073709551615"),
        ({"id": True}, "RequestEnvelope.request_id: expected an int, got bool"),
        ({"id": 4.0}, "RequestEnvelope.request_id: expected an int, got float"),
        ({"svc": ...}, "RequestEnvelope.service: missing (wire key 'svc')"),
        ({"svc": 5}, "RequestEnvelope.service: expected a str, got int"),
        ({"m": ""}, "RequestEnvelope.method: must not be empty"),
        ({"m": "M" * 65}, "RequestEnvelope.method: is 65 characters, at most 64 allowed"),
        ({"to": ...}, "RequestEnvelope.timeout_ms: missing (wire key 'to')"),
        ({"to": 0.0}, "RequestEnvelope.timeout_ms: must be > 0.0 and <= 600000.0, got 0.0"),
        ({"to": -5}, "RequestEnvelope.timeout_ms: must be > 0.0 and <= 600000.0, got -5.0"),
        (
            {"to": 600000.5},
            "RequestEnvelope.timeout_ms: must be > 0.0 and <= 600000.0, got 600000.5",
        ),
        ({"to": float("nan")}, "RequestEnvelope.timeout_ms: must be finite, got nan"),
        ({"to": float("inf")}, "RequestEnvelope.timeout_ms: must be finite, got inf"),
        ({"to": "250"}, "RequestEnvelope.timeout_ms: expected a float, got str"),
        ({"to": False}, "RequestEnvelope.timeout_ms: expected a float, got bool"),
        ({"b": ...}, "RequestEnvelope.body: missing (wire key 'b')"),
    ],
)
def test_bad_request_envelope_fields(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidField) as caught:
        decode_request(request_wire(**changes))
    assert str(caught.value) == message
    assert caught.value.status == StatusCode.INVALID_ARGUMENT
    expected_id = None if "id" in changes else 42
    assert caught.value.request_id == expected_id


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"m": "Train"}, "unknown method 'edgeis.Segmentation/Train'"),
        ({"svc": "edgeis.Other"}, "unknown service 'edgeis.Other'"),
        ({"svc": "edgeis.Other", "m": "Hello"}, "unknown service 'edgeis.Other'"),
    ],
)
def test_unknown_service_or_method_is_unimplemented(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(UnknownMethod) as caught:
        decode_request(request_wire(**changes))
    err = caught.value
    assert (str(err), err.status, err.request_id) == (message, StatusCode.UNIMPLEMENTED, 42)


def test_body_errors_carry_the_request_id() -> None:
    wire = msgpack.unpackb(request_bytes(HELLO))
    wire["b"]["fps"] = float("nan")
    envelope = decode_request(msgpack.packb(wire))
    with pytest.raises(InvalidField) as caught:
        decode_request_body(envelope)
    assert str(caught.value) == "Hello.fps: must be finite, got nan"
    assert caught.value.request_id == 42
    with pytest.raises(MalformedMessage, match=r"^InferRequest: expected a map, got list$") as bad:
        decode_request_body(decode_request(request_wire(b=[1])))
    assert bad.value.request_id == 42


def test_a_hand_built_envelope_with_an_unknown_method_is_refused() -> None:
    envelope = RequestEnvelope(1, SERVICE_SEGMENTATION, "Nope", 3, 10.0, {})
    with pytest.raises(UnknownMethod) as caught:
        decode_request_body(envelope)
    assert caught.value.request_id == 3


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"st": 5}, "ReplyEnvelope.status: unknown status code 5"),
        ({"st": -1}, "ReplyEnvelope.status: -1 is out of range 0..2147483647"),
        ({"st": "OK"}, "ReplyEnvelope.status: expected an int, got str"),
        ({"st": ...}, "ReplyEnvelope.status: missing (wire key 'st')"),
        ({"d": None}, "ReplyEnvelope.detail: expected a str, got None"),
        ({"d": "e" * 4097}, "ReplyEnvelope.detail: is 4097 characters, at most 4096 allowed"),
        ({"id": ...}, "ReplyEnvelope.request_id: missing (wire key 'id')"),
        ({"v": ...}, "ReplyEnvelope.version: missing (wire key 'v')"),
        ({"b": ...}, "ReplyEnvelope.body: missing (wire key 'b')"),
    ],
)
def test_bad_reply_envelope_fields(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidField) as caught:
        decode_reply(reply_wire(**changes))
    assert str(caught.value) == message


def test_reply_body_errors() -> None:
    with pytest.raises(MalformedMessage, match=r"^ReplyEnvelope: an OK reply has no body$"):
        decode_reply_body(decode_reply(reply_wire(b=None)), InferReply)
    with pytest.raises(InvalidField) as caught:
        decode_reply_body(decode_reply(reply_wire()), HelloReply)
    assert str(caught.value) == "HelloReply.model_name: missing (wire key 'model')"
    assert caught.value.request_id == 42
    with pytest.raises(TypeError):
        decode_reply_body(decode_reply(reply_wire()), Hello)  # type: ignore[arg-type]


def test_stats_envelope_errors() -> None:
    with pytest.raises(MalformedMessage, match=r"^Stats: expected a map, got int$"):
        decode_stats(msgpack.packb({"v": 1, "b": 3}))
    with pytest.raises(InvalidField, match=r"^StatsEnvelope\.body: missing \(wire key 'b'\)$"):
        decode_stats(msgpack.packb({"v": 1}))
    with pytest.raises(MalformedMessage, match=r"^StatsEnvelope: expected a map, got list$"):
        decode_stats(msgpack.packb([1]))
    with pytest.raises(InvalidField, match=r"^StatsEnvelope\.stats: expected a Stats, got Hello$"):
        encode_stats(HELLO)  # type: ignore[arg-type]


# Encoder argument checks: a bad envelope cannot be produced either.


def test_encode_request_checks_its_arguments() -> None:
    with pytest.raises(InvalidField) as caught:
        request_bytes(HELLO, method=METHOD_INFER)
    assert str(caught.value) == (
        "RequestEnvelope.message: edgeis.Segmentation/Infer takes an InferRequest, got Hello"
    )
    with pytest.raises(UnknownMethod, match=r"^unknown method 'edgeis.Segmentation/Foo'$"):
        request_bytes(method="Foo")
    with pytest.raises(InvalidField, match=r"^RequestEnvelope\.timeout_ms: must be > 0\.0"):
        request_bytes(timeout_ms=0)
    with pytest.raises(InvalidField, match=r"^RequestEnvelope\.request_id: 184467440737095516"):
        request_bytes(request_id=2**64)
    with pytest.raises(InvalidField, match=r"^RequestEnvelope\.service: expected a str, got None"):
        request_bytes(service=None)


def test_encode_reply_checks_its_arguments() -> None:
    with pytest.raises(InvalidField) as caught:
        encode_reply(request_id=1, status=StatusCode.OK)
    assert str(caught.value) == (
        "ReplyEnvelope.message: an OK reply carries a HelloReply or InferReply, got None"
    )
    with pytest.raises(InvalidField, match=r"a reply with status INTERNAL carries no message"):
        encode_reply(request_id=1, status=StatusCode.INTERNAL, message=INFER_REPLY)
    with pytest.raises(InvalidField, match=r"^ReplyEnvelope\.status: unknown status code 5$"):
        encode_reply(request_id=1, status=5, detail="x")  # type: ignore[arg-type]
    with pytest.raises(InvalidField, match=r"^ReplyEnvelope\.detail: expected a str, got int$"):
        encode_reply(request_id=1, status=StatusCode.INTERNAL, detail=3)  # type: ignore[arg-type]
    with pytest.raises(InvalidField, match=r"^ReplyEnvelope\.request_id: -1 is out of range"):
        encode_reply(request_id=-1, status=StatusCode.INTERNAL)


def test_encode_reply_always_sends_an_error_detail() -> None:
    long = decode_reply(encode_reply(request_id=1, status=14, detail="x" * 10_000))  # type: ignore[arg-type]
    assert long.status == StatusCode.UNAVAILABLE
    assert len(long.detail) == 4096 and long.detail.endswith("...")
    odd = decode_reply(encode_reply(request_id=1, status=StatusCode.INTERNAL, detail="bad \udc80"))
    assert odd.detail == "bad ?"


def test_a_protocol_error_maps_straight_to_an_error_reply() -> None:
    try:
        decode_request(request_wire(v=7))
    except ProtocolError as err:
        assert err.request_id is not None
        data = encode_reply(request_id=err.request_id, status=err.status, detail=str(err))
    envelope = decode_reply(data)
    assert (envelope.request_id, envelope.status) == (42, StatusCode.VERSION_MISMATCH)
    assert envelope.detail == "RequestEnvelope: protocol version 7, this peer speaks version 1"


def test_the_largest_valid_messages_fit_the_decoder_bounds() -> None:
    triangle = np.array([[0, 0], [5, 0], [0, 5]])
    prior = Prior(instance_id=1, class_id=1, box=(0, 0, 5, 5), rings=(triangle,) * 64)
    box = (0.0, 0.0, 1.0, 1.0)
    request = InferRequest(
        client_id="c",
        frame_id=1,
        capture_time_s=0.0,
        image=INFER.image,
        priors=(prior,) * 256,
        new_content_boxes=(box,) * 256,
        source_ref="s" * 256,
    )
    assert decode_request_body(decode_request(request_bytes(request))) == request
    instance = Instance(class_id=1, score=1.0, box=box, rings=(triangle,) * 64)
    reply = InferReply(
        frame_id=1, server_id="s", instances=(instance,) * 256, timings=INFER_REPLY.timings
    )
    data = encode_reply(request_id=1, status=StatusCode.OK, message=reply)
    assert decode_reply_body(decode_reply(data), InferReply) == reply
    hello_reply = HelloReply(
        server_id="s",
        model_name="m" * 256,
        class_names=("c" * 256,) * 1024,
        max_request_bytes=1,
        max_batch=1,
        max_image_width=1,
        max_image_height=1,
        codecs=("jpeg",) * 32,
    )
    data = encode_reply(request_id=1, status=StatusCode.OK, message=hello_reply)
    assert decode_reply_body(decode_reply(data), HelloReply) == hello_reply
