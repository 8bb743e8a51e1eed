"""The protocol's messages: frozen, keyword-only dataclasses, valid once built.

Each field reads ``name: Annotated[type, Wire("wire key", kind)]``: the wire key is the field's key
in the message's msgpack map, the kind its rules (``fields``, ``geometry``). Units: pixels for
geometry and image sizes, seconds for ``*_s``, milliseconds for ``*_ms`` and timings, bytes for
sizes. Ids used in key expressions (``client_id``, ``server_id``) are names as in ``keys``.

Service ``edgeis.Segmentation``: ``Hello`` -> ``HelloReply`` once per session, then
``InferRequest`` -> ``InferReply`` per offloaded frame. ``Stats`` is published, not requested.
"""

# No "from __future__ import annotations": the Wire(...) annotations are evaluated when each class
# is defined, so a mistake in them fails at import.
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from .fields import (
    Blob,
    FieldError,
    Flag,
    FloatRange,
    IntRange,
    MessageOf,
    Name,
    OptionalOf,
    Text,
    Token,
    TupleOf,
    Wire,
)
from .geometry import Box, BoxValue, Ring, RingList, TileGrid
from .limits import (
    MAX_BATCH,
    MAX_CLASS_ID,
    MAX_CLASSES,
    MAX_COORD,
    MAX_DURATION_MS,
    MAX_FOCAL_PX,
    MAX_FPS,
    MAX_I64,
    MAX_IMAGE_SIDE,
    MAX_INSTANCES,
    MAX_MESSAGE_BYTES,
    MAX_NAMES,
    MAX_RINGS,
    MAX_TEXT_CHARS,
    MAX_TILE_SIZE,
    MIN_TILE_SIZE,
)
from .message import Message

_ID = IntRange(0, MAX_I64)
_COUNT = IntRange(0, MAX_I64)
_SIDE = IntRange(1, MAX_IMAGE_SIDE)
_CLASS_ID = IntRange(0, MAX_CLASS_ID)
_MS = FloatRange(0.0, MAX_DURATION_MS)
_SECONDS = FloatRange(0.0)
_TOKENS = TupleOf(Token(), MAX_NAMES)
_RINGS = RingList(MAX_RINGS)


def _both_or_neither(first: int, second: int, path: str, what: str, meaning: str) -> None:
    """FieldError on ``path`` (the pair's first field) unless the pair of ``what`` sides are
    both 0 (``meaning``) or both set."""
    if (first == 0) != (second == 0):
        raise FieldError(
            f"{what} sides are both 0 ({meaning}) or both set, got {first} and {second}", path
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class Hello(Message):
    """A client introduces itself and its camera (pinhole intrinsics in pixels)."""

    client_id: Annotated[str, Wire("cid", Name())]
    fx: Annotated[float, Wire("fx", FloatRange(0.0, MAX_FOCAL_PX, lo_open=True))]
    fy: Annotated[float, Wire("fy", FloatRange(0.0, MAX_FOCAL_PX, lo_open=True))]
    cx: Annotated[float, Wire("cx", FloatRange(-MAX_COORD, MAX_COORD))]
    cy: Annotated[float, Wire("cy", FloatRange(-MAX_COORD, MAX_COORD))]
    width: Annotated[int, Wire("w", _SIDE)]
    height: Annotated[int, Wire("h", _SIDE)]
    fps: Annotated[float, Wire("fps", FloatRange(0.0, MAX_FPS, lo_open=True))]
    capabilities: Annotated[tuple[str, ...], Wire("caps", _TOKENS)] = ()


@dataclass(frozen=True, kw_only=True, eq=False)
class HelloReply(Message):
    """The server's answer to Hello: what it runs and the limits a client must respect.

    max_request_bytes: largest encoded request it accepts; max_batch: most requests per model call;
    max_image_width/height: pixels; codecs: image codec names it decodes.
    batch_source: how max_batch was set: "measured" (timed on the server's hardware at start),
    "cached" (timed there before) or "configured"; accelerated: whether the model uses the
    requests' priors (contour-instructed inference). Both came in a later revision: an older
    server's reply decodes with the defaults.
    input_min_side/input_max_side: the model's input resize, pixels (``input_scale``): it scales
    a frame so that its shorter side is input_min_side unless its longer side would pass
    input_max_side, so a frame sent larger than that carries pixels the model discards; 0: it
    said nothing of it (a server of an earlier revision), the device sends as captured.
    """

    server_id: Annotated[str, Wire("sid", Name())]
    model_name: Annotated[str, Wire("model", Text(1, MAX_TEXT_CHARS))]
    class_names: Annotated[
        tuple[str, ...], Wire("classes", TupleOf(Text(1, MAX_TEXT_CHARS), MAX_CLASSES))
    ]
    max_request_bytes: Annotated[int, Wire("max_req", IntRange(1, 2**31 - 1))]
    max_batch: Annotated[int, Wire("max_batch", IntRange(1, MAX_BATCH))]
    max_image_width: Annotated[int, Wire("max_w", _SIDE)]
    max_image_height: Annotated[int, Wire("max_h", _SIDE)]
    codecs: Annotated[tuple[str, ...], Wire("codecs", _TOKENS)]
    batch_source: Annotated[str, Wire("bsrc", Token())] = "configured"
    accelerated: Annotated[bool, Wire("accel", Flag())] = False
    input_min_side: Annotated[int, Wire("in_min", IntRange(0, MAX_IMAGE_SIDE))] = 0
    input_max_side: Annotated[int, Wire("in_max", IntRange(0, MAX_IMAGE_SIDE))] = 0

    def _check(self) -> None:
        _both_or_neither(
            self.input_min_side, self.input_max_side, "input_min_side", "input", "any size"
        )
        if self.input_max_side < self.input_min_side:
            raise FieldError(
                f"input_max_side {self.input_max_side} is below input_min_side "
                f"{self.input_min_side}",
                "input_max_side",
            )


def input_scale(width: int, height: int, min_side: int, max_side: int) -> float:
    """The factor by which a model whose input resize is (``min_side``, ``max_side``) (see
    ``HelloReply``; torchvision's ``GeneralizedRCNNTransform`` rule) scales a ``width`` x
    ``height`` frame, capped at 1: a frame sent at ``input_size`` reaches the model as the full
    one would, less the pixels the resize throws away. 1.0 when the sides are 0."""
    if min_side == 0:
        return 1.0
    return min(1.0, min_side / min(width, height), max_side / max(width, height))


def input_size(width: int, height: int, min_side: int, max_side: int) -> tuple[int, int]:
    """(width, height) of a ``width`` x ``height`` frame scaled by ``input_scale`` (rounded
    down, as torchvision's resize rounds, and at least 1)."""
    scale = input_scale(width, height, min_side, max_side)
    if scale >= 1.0:
        return width, height
    return max(1, int(width * scale + 1e-9)), max(1, int(height * scale + 1e-9))


@dataclass(frozen=True, kw_only=True, eq=False)
class RegionLayout(Message):
    """How the device classified the frame's tiles.

    tile_size: tile side, pixels (MIN_TILE_SIZE..MAX_TILE_SIZE);
    tiles: (rows, cols) uint8 TileClass values, row-major from the top-left tile; in an
        ImagePayload rows = ceil(height / tile_size) and cols = ceil(width / tile_size).
    """

    tile_size: Annotated[int, Wire("ts", IntRange(MIN_TILE_SIZE, MAX_TILE_SIZE))]
    tiles: Annotated[np.ndarray, Wire("tiles", TileGrid())]


@dataclass(frozen=True, kw_only=True, eq=False)
class ImagePayload(Message):
    """One encoded frame: ``data`` is the image in ``codec`` (e.g. "jpeg"), width x height pixels.

    The codec name is only checked for form here; the server answers INVALID_ARGUMENT for a codec
    it does not decode (its HelloReply lists the ones it does).
    """

    codec: Annotated[str, Wire("codec", Token())]
    width: Annotated[int, Wire("w", _SIDE)]
    height: Annotated[int, Wire("h", _SIDE)]
    data: Annotated[bytes, Wire("data", Blob(1, MAX_MESSAGE_BYTES))] = field(repr=False)
    regions: Annotated[
        RegionLayout | None, Wire("regions", OptionalOf(MessageOf(RegionLayout)))
    ] = None

    def _check(self) -> None:
        if self.regions is None:
            return
        size = self.regions.tile_size
        expected = (-(-self.height // size), -(-self.width // size))
        if self.regions.tiles.shape != expected:
            raise FieldError(
                f"grid is {self.regions.tiles.shape[0]}x{self.regions.tiles.shape[1]}, a "
                f"{self.width}x{self.height} image in {size}-pixel tiles needs "
                f"{expected[0]}x{expected[1]}",
                "regions.tiles",
            )


@dataclass(frozen=True, kw_only=True, eq=False)
class Prior(Message):
    """An object the device has transferred to this frame: its box and rings, pixels."""

    instance_id: Annotated[int, Wire("iid", _ID)]
    class_id: Annotated[int, Wire("cls", _CLASS_ID)]
    box: Annotated[Box, Wire("box", BoxValue())]
    rings: Annotated[tuple[Ring, ...], Wire("rings", _RINGS)]


@dataclass(frozen=True, kw_only=True, eq=False)
class InferRequest(Message):
    """A frame to segment.

    frame_id: the client's frame counter; capture_time_s: client clock, seconds, echoed in
    latency accounting only (the server does not compare it with its own clock);
    new_content_boxes: regions the device could not explain by transfer, pixels; a box that
    covers the whole frame (``full_frame_box``) asks for a full-frame search, as does a request
    with neither priors nor new-content boxes (``asks_full_search``);
    source_ref: names a dataset sequence for the ground-truth "oracle" segmenter, "" when none;
    result_width/result_height: the size the device shows results at, pixels, when it sent its
    frame scaled down to it (``input_size``): the reply's boxes and contours are drawn at that
    size, as the model would draw them on the captured frame; 0: at the image's own size.
    """

    client_id: Annotated[str, Wire("cid", Name())]
    frame_id: Annotated[int, Wire("fid", _ID)]
    capture_time_s: Annotated[float, Wire("t_cap", _SECONDS)]
    image: Annotated[ImagePayload, Wire("img", MessageOf(ImagePayload))]
    priors: Annotated[
        tuple[Prior, ...], Wire("priors", TupleOf(MessageOf(Prior), MAX_INSTANCES))
    ] = ()
    new_content_boxes: Annotated[
        tuple[Box, ...], Wire("ncb", TupleOf(BoxValue(), MAX_INSTANCES))
    ] = ()
    source_ref: Annotated[str, Wire("src", Text(0, MAX_TEXT_CHARS))] = ""
    result_width: Annotated[int, Wire("rw", IntRange(0, MAX_IMAGE_SIDE))] = 0
    result_height: Annotated[int, Wire("rh", IntRange(0, MAX_IMAGE_SIDE))] = 0

    def _check(self) -> None:
        _both_or_neither(
            self.result_width, self.result_height, "result_width", "result", "the image's size"
        )
        w, h = self.image.width, self.image.height
        if self.result_width and (self.result_width < w or self.result_height < h):
            raise FieldError(
                f"result size {self.result_width}x{self.result_height} is smaller than the "
                f"{w}x{h} image",
                "result_width",
            )

    def result_size(self) -> tuple[int, int]:
        """(width, height) the reply is drawn at: the result sides, or the image's."""
        if self.result_width:
            return self.result_width, self.result_height
        return self.image.width, self.image.height

    def asks_full_search(self) -> bool:
        """Whether the device asks for the whole frame to be searched: it names no region, or
        one of its new-content boxes covers the frame."""
        if not self.priors and not self.new_content_boxes:
            return True
        w, h = self.image.width, self.image.height
        return any(
            x0 <= 0 and y0 <= 0 and x1 >= w and y1 >= h for x0, y0, x1, y1 in self.new_content_boxes
        )


def full_frame_box(width: int, height: int) -> Box:
    """The new-content box that asks for a full-frame search of a ``width`` x ``height`` frame."""
    return (0.0, 0.0, float(width), float(height))


@dataclass(frozen=True, kw_only=True, eq=False)
class Instance(Message):
    """A segmented object: class id, score in [0, 1], box and contour rings, pixels."""

    class_id: Annotated[int, Wire("cls", _CLASS_ID)]
    score: Annotated[float, Wire("score", FloatRange(0.0, 1.0))]
    box: Annotated[Box, Wire("box", BoxValue())]
    rings: Annotated[tuple[Ring, ...], Wire("rings", _RINGS)]


@dataclass(frozen=True, kw_only=True, eq=False)
class ServerTimings(Message):
    """Where the server spent a request's time, ms; batch_size: requests in its model call."""

    queued_ms: Annotated[float, Wire("q", _MS)]
    decode_ms: Annotated[float, Wire("dec", _MS)]
    model_ms: Annotated[float, Wire("model", _MS)]
    encode_ms: Annotated[float, Wire("enc", _MS)]
    batch_size: Annotated[int, Wire("bs", IntRange(0, MAX_BATCH))]


@dataclass(frozen=True, kw_only=True, eq=False)
class InferReply(Message):
    """The instances found in frame ``frame_id`` by server ``server_id``."""

    frame_id: Annotated[int, Wire("fid", _ID)]
    server_id: Annotated[str, Wire("sid", Name())]
    instances: Annotated[
        tuple[Instance, ...], Wire("inst", TupleOf(MessageOf(Instance), MAX_INSTANCES))
    ]
    timings: Annotated[ServerTimings, Wire("tim", MessageOf(ServerTimings))]


@dataclass(frozen=True, kw_only=True, eq=False)
class Stats(Message):
    """What a server publishes about its load (``*_total`` count since start; time_s its clock, s).

    model_ms_p50: median model time over a recent window, ms, 0.0 before the first model call.
    max_batch: its batch limit (0: not said; an older server), batch_source: how it was set and
    accelerated: whether its model uses priors, as in HelloReply.
    """

    server_id: Annotated[str, Wire("sid", Name())]
    time_s: Annotated[float, Wire("t", _SECONDS)]
    queue_depth: Annotated[int, Wire("qd", _COUNT)]
    queue_capacity: Annotated[int, Wire("qcap", _COUNT)]
    in_flight: Annotated[int, Wire("infl", _COUNT)]
    requests_total: Annotated[int, Wire("req", _COUNT)]
    errors_total: Annotated[int, Wire("err", _COUNT)]
    batches_total: Annotated[int, Wire("bat", _COUNT)]
    mean_batch_size: Annotated[float, Wire("mbs", FloatRange(0.0, float(MAX_BATCH)))]
    model_ms_p50: Annotated[float, Wire("p50", _MS)]
    clients: Annotated[int, Wire("cli", _COUNT)]
    max_batch: Annotated[int, Wire("mb", IntRange(0, MAX_BATCH))] = 0
    batch_source: Annotated[str, Wire("bsrc", Text(0, MAX_TEXT_CHARS))] = ""
    accelerated: Annotated[bool, Wire("accel", Flag())] = False
