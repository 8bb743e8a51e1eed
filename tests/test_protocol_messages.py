"""Protocol messages: built valid or not at all; round trips, equality, every field rejection."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from typing import Any

import msgpack
import numpy as np
import pytest

from edgeis.protocol import (
    Hello,
    HelloReply,
    ImagePayload,
    InferReply,
    InferRequest,
    Instance,
    InvalidField,
    MalformedMessage,
    Message,
    Prior,
    ProtocolError,
    RegionLayout,
    ServerTimings,
    Stats,
    StatusCode,
    TileClass,
    decode_message,
    encode_message,
    input_scale,
    input_size,
)

SQUARE = np.array([[0, 0], [8, 0], [8, 6], [0, 6]], dtype=np.int32)
HOLE = np.array([[2, 2], [4, 2], [4, 4]], dtype=np.int32)


def hello(**overrides: Any) -> Hello:
    fields = dict(
        client_id="phone-1",
        fx=525.0,
        fy=525.0,
        cx=319.5,
        cy=239.5,
        width=640,
        height=480,
        fps=30.0,
        capabilities=("regions",),
    )
    return Hello(**{**fields, **overrides})


def hello_reply(**overrides: Any) -> HelloReply:
    fields = dict(
        server_id="edge-a",
        model_name="maskrcnn_resnet50_fpn",
        class_names=("__background__", "person", "traffic light"),
        max_request_bytes=4_000_000,
        max_batch=8,
        max_image_width=1920,
        max_image_height=1080,
        codecs=("jpeg", "png"),
    )
    return HelloReply(**{**fields, **overrides})


def region_layout(**overrides: Any) -> RegionLayout:
    tiles = np.zeros((8, 10), dtype=np.uint8)
    tiles[2:4, 3:5] = TileClass.DYNAMIC_OBJECT
    tiles[7, 9] = TileClass.NEW_CONTENT
    return RegionLayout(**{**dict(tile_size=64, tiles=tiles), **overrides})


def image(**overrides: Any) -> ImagePayload:
    fields = dict(codec="jpeg", width=640, height=480, data=b"\xff\xd8 jpeg bytes", regions=None)
    return ImagePayload(**{**fields, **overrides})


def prior(**overrides: Any) -> Prior:
    fields = dict(instance_id=4, class_id=1, box=(0.0, 0.0, 9.0, 7.0), rings=(SQUARE, HOLE))
    return Prior(**{**fields, **overrides})


def infer_request(**overrides: Any) -> InferRequest:
    fields = dict(
        client_id="phone-1",
        frame_id=120,
        capture_time_s=12.5,
        image=image(regions=region_layout()),
        priors=(prior(),),
        new_content_boxes=((100.0, 50.0, 160.0, 90.0),),
        source_ref="davis/bear",
    )
    return InferRequest(**{**fields, **overrides})


def instance(**overrides: Any) -> Instance:
    fields = dict(class_id=1, score=0.875, box=(0.0, 0.0, 9.0, 7.0), rings=(SQUARE, HOLE))
    return Instance(**{**fields, **overrides})


def timings(**overrides: Any) -> ServerTimings:
    fields = dict(queued_ms=1.5, decode_ms=2.25, model_ms=31.0, encode_ms=0.5, batch_size=2)
    return ServerTimings(**{**fields, **overrides})


def infer_reply(**overrides: Any) -> InferReply:
    fields = dict(
        frame_id=120,
        server_id="edge-a",
        instances=(instance(), instance(class_id=3, score=0.5, rings=(HOLE,))),
        timings=timings(),
    )
    return InferReply(**{**fields, **overrides})


def stats(**overrides: Any) -> Stats:
    fields = dict(
        server_id="edge-a",
        time_s=1000.25,
        queue_depth=3,
        queue_capacity=64,
        in_flight=2,
        requests_total=1234,
        errors_total=5,
        batches_total=700,
        mean_batch_size=1.76,
        model_ms_p50=28.5,
        clients=2,
    )
    return Stats(**{**fields, **overrides})


BUILDERS = [hello, hello_reply, region_layout, image, prior, infer_request, instance, timings]
BUILDERS += [infer_reply, stats]


@pytest.mark.parametrize("build", BUILDERS, ids=lambda b: b.__name__)
def test_every_message_round_trips_through_bytes(build: Any) -> None:
    message = build()
    data = encode_message(message)
    decoded = decode_message(data, type(message))
    assert decoded == message
    assert encode_message(decoded) == data


def test_optional_fields_round_trip_empty() -> None:
    for message in (
        hello(capabilities=()),
        image(regions=None),
        infer_request(priors=(), new_content_boxes=(), source_ref=""),
        infer_reply(instances=()),
        instance(rings=()),
    ):
        assert decode_message(encode_message(message), type(message)) == message


def test_messages_are_frozen_and_keyword_only() -> None:
    message = hello()
    with pytest.raises(dataclasses.FrozenInstanceError):
        message.fx = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        Hello("phone-1", 525.0, 525.0, 319.5, 239.5, 640, 480, 30.0)  # type: ignore[misc]


def test_arrays_are_private_read_only_copies() -> None:
    points = SQUARE.copy()
    tiles = np.zeros((8, 10), dtype=np.uint8)
    message = prior(rings=(points,))
    layout = region_layout(tiles=tiles)
    points[0, 0] = 99
    tiles[0, 0] = 3
    assert message.rings[0][0, 0] == 0
    assert layout.tiles[0, 0] == 0
    with pytest.raises(ValueError):
        message.rings[0][0, 0] = 1
    with pytest.raises(ValueError):
        layout.tiles[0, 0] = 1
    decoded = decode_message(encode_message(message), Prior)
    assert not decoded.rings[0].flags.writeable


def test_values_are_normalised() -> None:
    message = hello(fx=525, fps=np.float32(30.0), width=np.int64(640), capabilities=["a", "b"])
    assert type(message.fx) is float and type(message.fps) is float
    assert type(message.width) is int
    assert message.capabilities == ("a", "b")
    ring = prior(rings=[[[0, 0], [5, 0], [5, 5]]], box=np.array([0, 0, 5, 5])).rings[0]
    assert ring.dtype == np.int32 and ring.shape == (3, 2)
    tiles = region_layout(tiles=np.full((8, 10), 2, dtype=np.int64)).tiles
    assert tiles.dtype == np.uint8


def test_equality_compares_arrays_by_value() -> None:
    assert instance() == instance(rings=(SQUARE.copy(), HOLE.astype(np.int64)))
    assert instance() != instance(rings=(SQUARE, HOLE + 1))
    assert instance() != instance(rings=(SQUARE,))
    assert region_layout() != region_layout(tiles=np.zeros((8, 10), np.uint8))
    assert hello() != hello_reply()
    assert infer_reply() != infer_reply(instances=(instance(),))
    with pytest.raises(TypeError):
        hash(hello())


def test_invalid_field_is_a_protocol_error_with_path_and_status() -> None:
    with pytest.raises(InvalidField) as caught:
        prior(rings=(SQUARE, SQUARE[:1]))
    err = caught.value
    assert isinstance(err, ProtocolError)
    assert err.status == StatusCode.INVALID_ARGUMENT
    assert (err.message_type, err.field) == ("Prior", "rings[1]")
    assert err.reason == "ring has 1 point, needs >= 3"
    assert str(err) == "Prior.rings[1]: ring has 1 point, needs >= 3"


NAME_RULE = "(1..64 characters of A-Z a-z 0-9 _ . -)"
TOKEN_RULE = "(1..32 characters of A-Z a-z 0-9 _ . + -)"
NAN, INF = float("nan"), float("inf")

CONSTRUCTION_REJECTIONS: list[tuple[Any, dict[str, Any], str]] = [
    (hello, {"client_id": ""}, f"Hello.client_id: '' is not a valid name {NAME_RULE}"),
    (hello, {"client_id": "a/b"}, f"Hello.client_id: 'a/b' is not a valid name {NAME_RULE}"),
    (
        hello,
        {"client_id": "x" * 65},
        f"Hello.client_id: '{'x' * 65}' is not a valid name {NAME_RULE}",
    ),
    (hello, {"client_id": 7}, "Hello.client_id: expected a str, got int"),
    (hello, {"fx": 0.0}, "Hello.fx: must be > 0.0 and <= 1000000.0, got 0.0"),
    (hello, {"fx": NAN}, "Hello.fx: must be finite, got nan"),
    (hello, {"fy": INF}, "Hello.fy: must be finite, got inf"),
    (hello, {"fy": -INF}, "Hello.fy: must be finite, got -inf"),
    (hello, {"fx": "525"}, "Hello.fx: expected a float, got str"),
    (hello, {"fx": True}, "Hello.fx: expected a float, got bool"),
    (hello, {"cx": 1e6}, "Hello.cx: must be >= -65535 and <= 65535, got 1000000.0"),
    (hello, {"width": True}, "Hello.width: expected an int, got bool"),
    (hello, {"width": np.bool_(True)}, "Hello.width: expected an int, got bool"),
    (hello, {"width": 640.0}, "Hello.width: expected an int, got float"),
    (hello, {"width": 0}, "Hello.width: 0 is out of range 1..8192"),
    (hello, {"height": -1}, "Hello.height: -1 is out of range 1..8192"),
    (hello, {"height": 8193}, "Hello.height: 8193 is out of range 1..8192"),
    (hello, {"fps": 0}, "Hello.fps: must be > 0.0 and <= 1000.0, got 0.0"),
    (hello, {"capabilities": "regions"}, "Hello.capabilities: expected a sequence, got str"),
    (
        hello,
        {"capabilities": ("a b",)},
        f"Hello.capabilities[0]: 'a b' is not a valid name {TOKEN_RULE}",
    ),
    (hello, {"capabilities": ("x",) * 33}, "Hello.capabilities: has 33 items, at most 32 allowed"),
    (hello_reply, {"class_names": ("person", "")}, "HelloReply.class_names[1]: must not be empty"),
    (hello_reply, {"class_names": ("a", 1)}, "HelloReply.class_names[1]: expected a str, got int"),
    (
        hello_reply,
        {"class_names": ("\udc80",)},
        "HelloReply.class_names[0]: is not encodable as UTF-8 (it has a lone surrogate)",
    ),
    (
        hello_reply,
        {"model_name": "m" * 257},
        "HelloReply.model_name: is 257 characters, at most 256 allowed",
    ),
    (hello_reply, {"max_batch": 0}, "HelloReply.max_batch: 0 is out of range 1..4096"),
    (
        hello_reply,
        {"max_request_bytes": 2**31},
        "HelloReply.max_request_bytes: 2147483648 is out of range 1..2147483647",
    ),
    (hello_reply, {"codecs": ("",)}, f"HelloReply.codecs[0]: '' is not a valid name {TOKEN_RULE}"),
    (region_layout, {"tile_size": 4}, "RegionLayout.tile_size: 4 is out of range 8..1024"),
    (
        region_layout,
        {"tiles": np.full((2, 2), 4)},
        "RegionLayout.tiles: tile value 4 is not a TileClass (0..3)",
    ),
    (
        region_layout,
        {"tiles": np.full((2, 2), -1)},
        "RegionLayout.tiles: tile value -1 is not a TileClass (0..3)",
    ),
    (
        region_layout,
        {"tiles": np.zeros((2, 2))},
        "RegionLayout.tiles: expected integer TileClass values, got dtype float64",
    ),
    (
        region_layout,
        {"tiles": np.zeros(4, np.uint8)},
        "RegionLayout.tiles: expected a (rows, cols) array of TileClass values, got shape (4,)",
    ),
    (
        region_layout,
        {"tiles": np.zeros((0, 3), np.uint8)},
        "RegionLayout.tiles: tile grid is 0x3, each side must be 1..1024",
    ),
    (
        region_layout,
        {"tiles": np.zeros((1, 1025), np.uint8)},
        "RegionLayout.tiles: tile grid is 1x1025, each side must be 1..1024",
    ),
    (image, {"codec": ""}, f"ImagePayload.codec: '' is not a valid name {TOKEN_RULE}"),
    (image, {"data": b""}, "ImagePayload.data: is 0 bytes, needs 1..8388608"),
    (image, {"data": "jpeg"}, "ImagePayload.data: expected bytes, got str"),
    (image, {"width": 9000}, "ImagePayload.width: 9000 is out of range 1..8192"),
    (image, {"regions": "tiles"}, "ImagePayload.regions: expected a RegionLayout, got str"),
    (
        image,
        {"regions": RegionLayout(tile_size=64, tiles=np.zeros((2, 3), np.uint8))},
        "ImagePayload.regions.tiles: grid is 2x3, a 640x480 image in 64-pixel tiles needs 8x10",
    ),
    (prior, {"box": (0, 0, 10)}, "Prior.box: expected 4 numbers (x0, y0, x1, y1), got 3"),
    (prior, {"box": "abcd"}, "Prior.box: expected 4 numbers (x0, y0, x1, y1), got str"),
    (prior, {"box": (10, 0, 5, 5)}, "Prior.box: x0 > x1 (10.0 > 5.0)"),
    (prior, {"box": (0, 5, 5, 0)}, "Prior.box: y0 > y1 (5.0 > 0.0)"),
    (prior, {"box": (0, 0, NAN, 1)}, "Prior.box[2]: must be finite, got nan"),
    (prior, {"box": (0, 0, 70000, 1)}, "Prior.box[2]: must be >= -65535 and <= 65535, got 70000.0"),
    (prior, {"box": (0, False, 1, 1)}, "Prior.box[1]: expected a float, got bool"),
    (prior, {"instance_id": -1}, "Prior.instance_id: -1 is out of range 0..9223372036854775807"),
    (prior, {"class_id": 65536}, "Prior.class_id: 65536 is out of range 0..65535"),
    (prior, {"rings": SQUARE}, "Prior.rings: expected a sequence of rings, got ndarray"),
    (prior, {"rings": (SQUARE[:2],)}, "Prior.rings[0]: ring has 2 points, needs >= 3"),
    (prior, {"rings": (SQUARE, SQUARE[:1])}, "Prior.rings[1]: ring has 1 point, needs >= 3"),
    (prior, {"rings": (SQUARE[:0],)}, "Prior.rings[0]: ring has 0 points, needs >= 3"),
    (
        prior,
        {"rings": (SQUARE.astype(float),)},
        "Prior.rings[0]: expected integer pixel coordinates, got dtype float64",
    ),
    (
        prior,
        {"rings": (SQUARE.astype(bool),)},
        "Prior.rings[0]: expected integer pixel coordinates, got dtype bool",
    ),
    (
        prior,
        {"rings": (SQUARE.reshape(-1),)},
        "Prior.rings[0]: expected an (N, 2) array of (x, y) points, got shape (8,)",
    ),
    (
        prior,
        {"rings": (np.zeros((3, 3), int),)},
        "Prior.rings[0]: expected an (N, 2) array of (x, y) points, got shape (3, 3)",
    ),
    (
        prior,
        {"rings": ([[0, 0], [1], [2, 2]],)},
        "Prior.rings[0]: expected an (N, 2) array of (x, y) points",
    ),
    (
        prior,
        {"rings": (SQUARE * 20000,)},
        "Prior.rings[0]: coordinate 160000 is out of range -65535..65535",
    ),
    (
        prior,
        {"rings": (SQUARE - 70000,)},
        "Prior.rings[0]: coordinate -70000 is out of range -65535..65535",
    ),
    (
        prior,
        {"rings": (np.zeros((4097, 2), int),)},
        "Prior.rings[0]: ring has 4097 points, at most 4096 allowed",
    ),
    (prior, {"rings": (SQUARE,) * 65}, "Prior.rings: has 65 rings, at most 64 allowed"),
    (instance, {"score": 1.5}, "Instance.score: must be >= 0.0 and <= 1.0, got 1.5"),
    (instance, {"score": -0.1}, "Instance.score: must be >= 0.0 and <= 1.0, got -0.1"),
    (instance, {"class_id": 1.0}, "Instance.class_id: expected an int, got float"),
    (
        infer_request,
        {"frame_id": -1},
        "InferRequest.frame_id: -1 is out of range 0..9223372036854775807",
    ),
    (
        infer_request,
        {"capture_time_s": -1.0},
        "InferRequest.capture_time_s: must be >= 0.0, got -1.0",
    ),
    (
        infer_request,
        {"capture_time_s": NAN},
        "InferRequest.capture_time_s: must be finite, got nan",
    ),
    (infer_request, {"image": None}, "InferRequest.image: expected an ImagePayload, got None"),
    (
        infer_request,
        {"priors": (instance(),)},
        "InferRequest.priors[0]: expected a Prior, got Instance",
    ),
    (
        infer_request,
        {"priors": (prior(),) * 257},
        "InferRequest.priors: has 257 items, at most 256 allowed",
    ),
    (
        infer_request,
        {"new_content_boxes": ((0, 0, 1),)},
        "InferRequest.new_content_boxes[0]: expected 4 numbers (x0, y0, x1, y1), got 3",
    ),
    (
        infer_request,
        {"new_content_boxes": ((0, 0, 1, INF),)},
        "InferRequest.new_content_boxes[0][3]: must be finite, got inf",
    ),
    (
        infer_request,
        {"source_ref": "s" * 257},
        "InferRequest.source_ref: is 257 characters, at most 256 allowed",
    ),
    (infer_request, {"source_ref": None}, "InferRequest.source_ref: expected a str, got None"),
    (
        timings,
        {"model_ms": -1.0},
        "ServerTimings.model_ms: must be >= 0.0 and <= 10000000.0, got -1.0",
    ),
    (timings, {"queued_ms": NAN}, "ServerTimings.queued_ms: must be finite, got nan"),
    (timings, {"batch_size": True}, "ServerTimings.batch_size: expected an int, got bool"),
    (
        infer_reply,
        {"instances": (instance(),) * 257},
        "InferReply.instances: has 257 items, at most 256 allowed",
    ),
    (
        infer_reply,
        {"instances": instance()},
        "InferReply.instances: expected a sequence, got Instance",
    ),
    (infer_reply, {"timings": None}, "InferReply.timings: expected a ServerTimings, got None"),
    (
        infer_reply,
        {"server_id": "edge a"},
        f"InferReply.server_id: 'edge a' is not a valid name {NAME_RULE}",
    ),
    (
        hello_reply,
        {"input_min_side": 320},
        "HelloReply.input_min_side: input sides are both 0 (any size) or both set, got 320 and 0",
    ),
    (
        hello_reply,
        {"input_min_side": 320, "input_max_side": 300},
        "HelloReply.input_max_side: input_max_side 300 is below input_min_side 320",
    ),
    (
        infer_request,
        {"result_width": 128},
        "InferRequest.result_width: result sides are both 0 (the image's size) or both set, "
        "got 128 and 0",
    ),
    (
        infer_request,
        {"result_width": 320, "result_height": 240},
        "InferRequest.result_width: result size 320x240 is smaller than the 640x480 image",
    ),
    (stats, {"queue_depth": -1}, "Stats.queue_depth: -1 is out of range 0..9223372036854775807"),
    (stats, {"mean_batch_size": NAN}, "Stats.mean_batch_size: must be finite, got nan"),
    (stats, {"model_ms_p50": INF}, "Stats.model_ms_p50: must be finite, got inf"),
    (
        stats,
        {"requests_total": 2**63},
        "Stats.requests_total: 9223372036854775808 is out of range 0..9223372036854775807",
    ),
]


@pytest.mark.parametrize(("build", "overrides", "message"), CONSTRUCTION_REJECTIONS)
def test_a_bad_field_cannot_be_built(build: Any, overrides: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidField) as caught:
        build(**overrides)
    assert str(caught.value) == message
    assert caught.value.status == StatusCode.INVALID_ARGUMENT


def test_nested_construction_errors_name_the_inner_message() -> None:
    with pytest.raises(InvalidField, match=r"^Instance\.rings\[0\]: ring has 2 points"):
        infer_reply(instances=(instance(rings=(SQUARE[:2],)),))


# Decoding: messages arrive as maps; corrupt one field of a valid map at a time.


def wire_of(message: Message) -> dict[str, Any]:
    return msgpack.unpackb(encode_message(message))


def decode_wire(wire: Any, message_type: type[Message]) -> Message:
    return decode_message(msgpack.packb(wire, use_bin_type=True), message_type)


def _infer_reply_wire_with_short_ring() -> dict[str, Any]:
    wire = wire_of(infer_reply(instances=(instance(),) * 3))
    wire["inst"][2]["rings"] = {"n": [1, 3], "xy": HOLE[:1].tobytes() + HOLE.tobytes()}
    return wire


def _set(wire: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    target = wire
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return wire


_DELETE = object()

DECODE_REJECTIONS: list[tuple[Any, tuple[Any, ...], Any, str]] = [
    (hello, ("cid",), _DELETE, "Hello.client_id: missing (wire key 'cid')"),
    (hello, ("w",), "640", "Hello.width: expected an int, got str"),
    (hello, ("w",), True, "Hello.width: expected an int, got bool"),
    (hello, ("w",), 640.0, "Hello.width: expected an int, got float"),
    (hello, ("fx",), None, "Hello.fx: expected a float, got None"),
    (hello, ("fx",), NAN, "Hello.fx: must be finite, got nan"),
    (hello, ("fy",), -INF, "Hello.fy: must be finite, got -inf"),
    (hello, ("cid",), b"phone-1", "Hello.client_id: expected a str, got bytes"),
    (hello, ("caps",), "regions", "Hello.capabilities: expected an array, got str"),
    (hello, ("caps",), ["ok"] * 33, "Hello.capabilities: has 33 items, at most 32 allowed"),
    (hello_reply, ("classes", 1), 5, "HelloReply.class_names[1]: expected a str, got int"),
    (image, ("data",), "jpeg", "ImagePayload.data: expected bytes, got str"),
    (image, ("h",), 0, "ImagePayload.height: 0 is out of range 1..8192"),
    (
        instance,
        ("rings",),
        [[0, 0]],
        "Instance.rings: expected a map with keys 'n' and 'xy', got list",
    ),
    (
        instance,
        ("rings", "xy"),
        "xy",
        "Instance.rings: wire key 'xy' (ring points): expected bytes, got str",
    ),
    (
        instance,
        ("rings", "n"),
        _DELETE,
        "Instance.rings: wire key 'n' (points per ring): expected an array, got None",
    ),
    (
        instance,
        ("rings", "n"),
        [4, 4],
        "Instance.rings: ring point data is 56 bytes, the point counts need 64 (8 a point)",
    ),
    (
        instance,
        ("rings", "n"),
        [True, 6],
        "Instance.rings[0]: point count True is not a non-negative int",
    ),
    (
        instance,
        ("rings", "n"),
        [8, -1],
        "Instance.rings[1]: point count -1 is not a non-negative int",
    ),
    (instance, ("rings", "n"), [4] * 65, "Instance.rings: has 65 rings, at most 64 allowed"),
    (instance, ("rings", "n"), [2, 5], "Instance.rings[0]: ring has 2 points, needs >= 3"),
    (
        instance,
        ("box",),
        [0.0, 0.0, 1.0],
        "Instance.box: expected 4 numbers (x0, y0, x1, y1), got 3",
    ),
    (instance, ("box",), {"x0": 0}, "Instance.box: expected 4 numbers (x0, y0, x1, y1), got dict"),
    (instance, ("score",), 2, "Instance.score: must be >= 0.0 and <= 1.0, got 2.0"),
    (
        region_layout,
        ("tiles", "d"),
        b"\x00" * 79,
        "RegionLayout.tiles: tile data is 79 bytes, a 8x10 grid needs 80",
    ),
    (
        region_layout,
        ("tiles", "r"),
        False,
        "RegionLayout.tiles: wire key 'r' (grid side): expected an int, got bool",
    ),
    (
        region_layout,
        ("tiles", "c"),
        2000,
        "RegionLayout.tiles: tile grid is 8x2000, each side must be 1..1024",
    ),
    (
        region_layout,
        ("tiles", "d"),
        "tiles",
        "RegionLayout.tiles: wire key 'd' (tiles): expected bytes, got str",
    ),
    (
        region_layout,
        ("tiles",),
        b"\x00",
        "RegionLayout.tiles: expected a map with keys 'r', 'c' and 'd', got bytes",
    ),
    (
        region_layout,
        ("tiles", "d"),
        b"\x09" * 80,
        "RegionLayout.tiles: tile value 9 is not a TileClass (0..3)",
    ),
    (
        infer_request,
        ("img", "regions", "tiles", "d"),
        b"\x00",
        "InferRequest.image.regions.tiles: tile data is 1 byte, a 8x10 grid needs 80",
    ),
    (infer_request, ("img",), [1], "InferRequest.image: expected a map, got list"),
    (
        infer_request,
        ("img", "codec"),
        _DELETE,
        "InferRequest.image.codec: missing (wire key 'codec')",
    ),
    (
        infer_request,
        ("priors", 0, "iid"),
        True,
        "InferRequest.priors[0].instance_id: expected an int, got bool",
    ),
    (
        infer_request,
        ("priors", 0, "rings", "n"),
        [3, 3, 1],
        "InferRequest.priors[0].rings[2]: ring has 1 point, needs >= 3",
    ),
    (
        infer_request,
        ("ncb", 0, 0),
        NAN,
        "InferRequest.new_content_boxes[0][0]: must be finite, got nan",
    ),
    (infer_reply, ("inst", 1), 7, "InferReply.instances[1]: expected a map, got int"),
    (
        infer_reply,
        ("inst",),
        [{}] * 257,
        "InferReply.instances: has 257 items, at most 256 allowed",
    ),
    (infer_reply, ("tim",), [1.0], "InferReply.timings: expected a map, got list"),
    (infer_reply, ("tim", "bs"), -2, "InferReply.timings.batch_size: -2 is out of range 0..4096"),
    (stats, ("t",), INF, "Stats.time_s: must be finite, got inf"),
]


@pytest.mark.parametrize(("build", "path", "value", "message"), DECODE_REJECTIONS)
def test_a_bad_field_is_rejected_on_decode(
    build: Any, path: tuple[Any, ...], value: Any, message: str
) -> None:
    original = build()
    wire = _set(wire_of(original), path, value)
    with pytest.raises(InvalidField) as caught:
        decode_wire(wire, type(original))
    assert str(caught.value) == message
    assert caught.value.status == StatusCode.INVALID_ARGUMENT


def test_a_one_point_ring_deep_in_a_reply_names_its_path() -> None:
    with pytest.raises(InvalidField) as caught:
        decode_wire(_infer_reply_wire_with_short_ring(), InferReply)
    assert str(caught.value) == "InferReply.instances[2].rings[0]: ring has 1 point, needs >= 3"
    assert caught.value.field == "instances[2].rings[0]"


@pytest.mark.parametrize("body", [[1, 2], "hello", None, 3, b"\x80"])
def test_a_body_that_is_not_a_map_is_malformed(body: Any) -> None:
    with pytest.raises(MalformedMessage, match=r"^Hello: expected a map, got "):
        decode_wire(body, Hello)


def test_unknown_keys_are_ignored_and_absent_defaults_filled() -> None:
    wire = wire_of(infer_request())
    wire["future_field"] = {"anything": [1, 2]}
    wire["img"]["exposure_us"] = 1000
    assert decode_wire(wire, InferRequest) == infer_request()
    for key in ("priors", "ncb", "src"):
        del wire[key]
    del wire["img"]["regions"]
    expected = infer_request(
        priors=(), new_content_boxes=(), source_ref="", image=image(regions=None)
    )
    assert decode_wire(wire, InferRequest) == expected


def test_byte_string_map_keys_do_not_stand_in_for_str_keys() -> None:
    wire = wire_of(hello())
    wire[b"cid"] = wire.pop("cid")
    with pytest.raises(InvalidField, match=r"missing \(wire key 'cid'\)"):
        decode_wire(wire, Hello)


def test_wire_keys_and_order_are_the_documented_ones() -> None:
    assert list(wire_of(hello())) == ["cid", "fx", "fy", "cx", "cy", "w", "h", "fps", "caps"]
    assert list(wire_of(infer_request())) == [
        "cid", "fid", "t_cap", "img", "priors", "ncb", "src", "rw", "rh"
    ]  # fmt: skip
    assert list(wire_of(infer_reply())) == ["fid", "sid", "inst", "tim"]
    rings = wire_of(instance())["rings"]
    assert rings["n"] == [4, 3]
    assert rings["xy"] == np.concatenate([SQUARE, HOLE]).astype("<i4").tobytes()
    tiles = wire_of(region_layout())["tiles"]
    assert (tiles["r"], tiles["c"], len(tiles["d"])) == (8, 10, 80)


def test_the_protocol_package_imports_no_io() -> None:
    code = (
        "import sys, edgeis.protocol; "
        "io = {'zenoh', 'asyncio', 'socket'}; "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in io); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_input_size_is_the_models_own_resize_never_larger() -> None:
    assert input_size(640, 480, 320, 428) == (426, 320)  # as torchvision resizes it
    assert input_size(1280, 480, 320, 428) == (428, 160)  # the long side's limit binds
    assert input_size(320, 240, 320, 428) == (320, 240)  # never scaled up
    assert input_size(640, 480, 0, 0) == (640, 480) and input_scale(640, 480, 0, 0) == 1.0
