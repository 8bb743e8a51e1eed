"""Stored byte fixtures: old bytes must decode to the same messages and re-encode identically.

The ``.bin`` files in tests/fixtures/protocol were written by ``make_fixtures.py`` there. The
messages are built again here, independently, so that a wire change (a renamed key, a new required
field, another number encoding) fails this test instead of silently breaking old peers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from edgeis.protocol import (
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
    Message,
    Prior,
    RegionLayout,
    RemoteError,
    ServerTimings,
    Stats,
    StatusCode,
    decode_message,
    decode_reply,
    decode_reply_body,
    decode_request,
    decode_request_body,
    decode_stats,
    encode_message,
    encode_reply,
    encode_request,
    encode_stats,
)

FIXTURES = Path(__file__).parent / "fixtures" / "protocol"

RING = np.array([[10, 20], [40, 20], [40, 60], [10, 60]])
HOLE = np.array([[20, 30], [30, 30], [25, 40]])
BOX = (10.0, 20.0, 41.0, 61.0)

HELLO = Hello(
    client_id="phone-1",
    fx=525.0,
    fy=525.5,
    cx=319.5,
    cy=239.5,
    width=640,
    height=480,
    fps=30.0,
    capabilities=("regions", "priors"),
)
HELLO_REPLY = HelloReply(
    server_id="edge-a",
    model_name="maskrcnn_resnet50_fpn",
    class_names=("__background__", "box", "cylinder"),
    max_request_bytes=8 * 1024 * 1024,
    max_batch=8,
    max_image_width=1920,
    max_image_height=1080,
    codecs=("jpeg", "png"),
    batch_source="measured",
    accelerated=True,
    input_min_side=320,
    input_max_side=428,
)
REGION_LAYOUT = RegionLayout(tile_size=32, tiles=[[0, 1], [2, 3]])
IMAGE_PAYLOAD = ImagePayload(
    codec="jpeg",
    width=64,
    height=48,
    data=b"\xff\xd8\xff\xe0fixture\xff\xd9",
    regions=REGION_LAYOUT,
)
PRIOR = Prior(instance_id=7, class_id=2, box=BOX, rings=(RING, HOLE))
INFER_REQUEST = InferRequest(
    client_id="phone-1",
    frame_id=300,
    capture_time_s=10.0,
    image=IMAGE_PAYLOAD,
    priors=(PRIOR,),
    new_content_boxes=((0.0, 0.0, 16.5, 12.25),),
    source_ref="synthetic/easy/seed-3",
    result_width=128,
    result_height=96,
)
INSTANCE = Instance(class_id=1, score=0.75, box=BOX, rings=(RING,))
SERVER_TIMINGS = ServerTimings(
    queued_ms=1.5, decode_ms=2.0, model_ms=33.25, encode_ms=0.5, batch_size=2
)
INFER_REPLY = InferReply(
    frame_id=300,
    server_id="edge-a",
    instances=(
        INSTANCE,
        Instance(class_id=3, score=0.5, box=(20.0, 30.0, 31.0, 41.0), rings=(HOLE,)),
    ),
    timings=SERVER_TIMINGS,
)
STATS = Stats(
    server_id="edge-a",
    time_s=1234.5,
    queue_depth=2,
    queue_capacity=64,
    in_flight=1,
    requests_total=1000,
    errors_total=3,
    batches_total=600,
    mean_batch_size=1.625,
    model_ms_p50=31.5,
    clients=2,
    max_batch=1,
    batch_source="measured",
    accelerated=True,
)
INFER_REQUEST_ID = 2**40 + 5

MESSAGE_FIXTURES: dict[str, Message] = {
    "hello.bin": HELLO,
    "hello_reply.bin": HELLO_REPLY,
    "region_layout.bin": REGION_LAYOUT,
    "image_payload.bin": IMAGE_PAYLOAD,
    "prior.bin": PRIOR,
    "infer_request.bin": INFER_REQUEST,
    "instance.bin": INSTANCE,
    "server_timings.bin": SERVER_TIMINGS,
    "infer_reply.bin": INFER_REPLY,
}


def stored(name: str) -> bytes:
    return (FIXTURES / name).read_bytes()


@pytest.mark.parametrize("name", sorted(MESSAGE_FIXTURES))
def test_stored_message_decodes_and_re_encodes_identically(name: str) -> None:
    expected = MESSAGE_FIXTURES[name]
    data = stored(name)
    decoded = decode_message(data, type(expected))
    assert decoded == expected
    assert encode_message(decoded) == data
    assert encode_message(expected) == data


def test_stored_stats() -> None:
    data = stored("stats.bin")
    assert decode_stats(data) == STATS
    assert encode_stats(STATS) == data


@pytest.mark.parametrize(
    ("name", "method", "request_id", "timeout_ms", "message"),
    [
        ("request_hello.bin", METHOD_HELLO, 1, 1000.0, HELLO),
        ("request_infer.bin", METHOD_INFER, INFER_REQUEST_ID, 250.0, INFER_REQUEST),
    ],
)
def test_stored_request_envelope(
    name: str, method: str, request_id: int, timeout_ms: float, message: Any
) -> None:
    data = stored(name)
    envelope = decode_request(data)
    assert (envelope.version, envelope.service, envelope.method) == (
        PROTOCOL_VERSION,
        SERVICE_SEGMENTATION,
        method,
    )
    assert (envelope.request_id, envelope.timeout_ms) == (request_id, timeout_ms)
    assert decode_request_body(envelope) == message
    again = encode_request(
        service=SERVICE_SEGMENTATION,
        method=method,
        request_id=request_id,
        timeout_ms=timeout_ms,
        message=message,
    )
    assert again == data


def test_stored_ok_reply_envelope() -> None:
    data = stored("reply_infer.bin")
    envelope = decode_reply(data)
    assert (envelope.request_id, envelope.status, envelope.detail) == (
        INFER_REQUEST_ID,
        StatusCode.OK,
        "",
    )
    assert decode_reply_body(envelope, InferReply) == INFER_REPLY
    again = encode_reply(request_id=INFER_REQUEST_ID, status=StatusCode.OK, message=INFER_REPLY)
    assert again == data


def test_stored_error_reply_envelope() -> None:
    data = stored("reply_error.bin")
    envelope = decode_reply(data)
    detail = "deadline passed after 250.0 ms in queue"
    assert (envelope.request_id, envelope.status, envelope.detail) == (
        9,
        StatusCode.DEADLINE_EXCEEDED,
        detail,
    )
    with pytest.raises(RemoteError):
        decode_reply_body(envelope, InferReply)
    assert encode_reply(request_id=9, status=StatusCode.DEADLINE_EXCEEDED, detail=detail) == data


def test_stored_bytes_spell_out_the_documented_wire_form() -> None:
    """Two fixtures read as plain msgpack, so the wire form is visible in one place."""
    assert msgpack.unpackb(stored("server_timings.bin")) == {
        "q": 1.5,
        "dec": 2.0,
        "model": 33.25,
        "enc": 0.5,
        "bs": 2,
    }
    assert msgpack.unpackb(stored("instance.bin")) == {
        "cls": 1,
        "score": 0.75,
        "box": [10.0, 20.0, 41.0, 61.0],
        "rings": {"n": [4], "xy": RING.astype("<i4").tobytes()},
    }
    assert msgpack.unpackb(stored("region_layout.bin")) == {
        "ts": 32,
        "tiles": {"r": 2, "c": 2, "d": b"\x00\x01\x02\x03"},
    }
    assert msgpack.unpackb(stored("reply_error.bin")) == {
        "v": 1,
        "id": 9,
        "st": 4,
        "d": "deadline passed after 250.0 ms in queue",
        "b": None,
    }


def test_bytes_of_the_revision_before_the_batch_fields_still_decode_to_the_defaults() -> None:
    """A server of the earlier revision sent HelloReply and Stats without batch_source,
    accelerated and max_batch: a client of this revision reads them with the defaults, and the
    bytes of this revision carry the new fields under new keys only (what an older peer, which
    ignores unknown keys, skips)."""
    older = decode_message(stored("hello_reply_older.bin"), HelloReply)
    assert older == dataclasses.replace(
        HELLO_REPLY, batch_source="configured", accelerated=False, input_min_side=0,
        input_max_side=0,
    )  # fmt: skip
    older_stats = decode_stats(stored("stats_older.bin"))
    assert older_stats == dataclasses.replace(
        STATS, max_batch=0, batch_source="", accelerated=False
    )
    new_keys = set(msgpack.unpackb(stored("hello_reply_before_input.bin"))) - set(
        msgpack.unpackb(stored("hello_reply_older.bin"))
    )
    assert new_keys == {"bsrc", "accel"}
    stats_keys = set(msgpack.unpackb(stored("stats.bin"))["b"]) - set(
        msgpack.unpackb(stored("stats_older.bin"))["b"]
    )
    assert stats_keys == {"mb", "bsrc", "accel"}


def test_a_hello_reply_without_input_sides_decodes_to_any_size() -> None:
    """A server of the revision before the input sides said nothing of its model's resize: a
    client reads (0, 0), "any size", and sends its frames as captured."""
    before = decode_message(stored("hello_reply_before_input.bin"), HelloReply)
    assert before == dataclasses.replace(HELLO_REPLY, input_min_side=0, input_max_side=0)
    new_keys = set(msgpack.unpackb(stored("hello_reply.bin"))) - set(
        msgpack.unpackb(stored("hello_reply_before_input.bin"))
    )
    assert new_keys == {"in_min", "in_max"}


def test_an_infer_request_without_a_result_size_is_answered_at_its_images() -> None:
    """A device of the revision before the result size sent none: the server reads (0, 0) and
    draws the reply at the image's own size."""
    before = decode_message(stored("infer_request_before_result.bin"), InferRequest)
    assert before == dataclasses.replace(INFER_REQUEST, result_width=0, result_height=0)
    assert before.result_size() == (64, 48)
    new_keys = set(msgpack.unpackb(stored("infer_request.bin"))) - set(
        msgpack.unpackb(stored("infer_request_before_result.bin"))
    )
    assert new_keys == {"rw", "rh"}


def test_every_stored_file_is_checked() -> None:
    names = {path.name for path in FIXTURES.glob("*.bin")}
    checked = set(MESSAGE_FIXTURES) | {
        "hello_reply_older.bin",
        "hello_reply_before_input.bin",
        "infer_request_before_result.bin",
        "stats_older.bin",
        "stats.bin",
        "request_hello.bin",
        "request_infer.bin",
        "reply_infer.bin",
        "reply_error.bin",
    }
    assert names == checked


def test_stored_request_keys_of_both_layouts_parse_and_rebuild() -> None:
    from edgeis.protocol import client_query_key, parse_request_key, server_query_key

    lines = (FIXTURES / "request_keys.txt").read_text().splitlines()
    layouts = []
    for line in lines:
        layout, key = line.split(" ")
        parsed = parse_request_key(key)
        layouts.append(parsed.layout)
        assert parsed.layout == int(layout)
        if parsed.client_id is None:
            rebuilt = server_query_key(parsed.server_id, parsed.service, parsed.method)
        else:
            rebuilt = client_query_key(
                parsed.server_id, parsed.client_id, parsed.service, parsed.method
            )
        assert rebuilt == key
    assert layouts == [1, 1, 2, 2]
