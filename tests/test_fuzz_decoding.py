"""Property tests of the server's image and tile decoding paths and the device's contour decoding.

Hostile inputs here are well-formed messages carrying bad images: random bytes under every codec
the server decodes, valid images with flipped bytes, headers that lie about their size
(decompression bombs), tiled payloads with lying layers, zero-size and oversized images, hostile
tile grids; and replies with hostile contours for the device to rasterise. Each yields a clear
error for that request alone; nothing else escapes and nothing allocates more than the declared
image.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from edgeis.encoding.decoders import decodable_codecs, decode_image
from edgeis.encoding.errors import CodecError
from edgeis.masks import rings_to_mask
from edgeis.protocol import ImagePayload, InferRequest, InvalidField, RegionLayout, StatusCode
from edgeis.server.imageguard import ImageHeaderError, check_image_header, image_header_size
from edgeis.server.inference import BatchInference, InferenceResult, RequestFailed
from edgeis.server.segmenters import Detection
from tests.hostile_inputs import jpeg_bomb, png_claiming

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
STILL = {"jpeg": ".jpg", "png": ".png", "webp": ".webp"}


class OneSquare:
    name = "square"
    class_names = ("background", "box")
    input_sides = (0, 0)

    def segment(self, tasks):
        out = []
        for task in tasks:
            mask = np.zeros(task.image.shape[:2], bool)
            mask[: max(1, mask.shape[0] // 2), : max(1, mask.shape[1] // 2)] = True
            out.append([Detection(class_id=1, score=0.8, mask=mask)])
        return out


WORKER = BatchInference(OneSquare(), contour_epsilon_px=1.0)


def encoded(codec: str, width: int, height: int, seed: int = 0) -> bytes:
    image = np.random.default_rng(seed).integers(0, 255, (height, width, 3), dtype=np.uint8)
    ok, data = cv2.imencode(STILL[codec], image)
    assert ok
    return data.tobytes()


def frame(image: ImagePayload) -> InferRequest:
    return InferRequest(client_id="fuzz", frame_id=1, capture_time_s=0.0, image=image)


def regions_for(width: int, height: int, size: int, data: st.DataObject) -> RegionLayout:
    shape = (-(-height // size), -(-width // size))
    tiles = data.draw(arrays(np.uint8, shape, elements=st.integers(0, 3)))
    return RegionLayout(tile_size=size, tiles=tiles)


def served(image: ImagePayload) -> InferenceResult | RequestFailed:
    """What the server's admission and worker make of ``image`` (refused, failed or served)."""
    try:
        check_image_header(image)
    except ImageHeaderError as error:
        return RequestFailed(StatusCode.INVALID_ARGUMENT, f"image: {error}")
    (outcome,) = WORKER([frame(image)])
    return outcome


def assert_clear_error_or_served(outcome: object, image: ImagePayload) -> None:
    if isinstance(outcome, RequestFailed):
        assert outcome.status == StatusCode.INVALID_ARGUMENT and outcome.detail
    else:
        assert isinstance(outcome, InferenceResult)
        for instance in outcome.instances:
            x0, y0, x1, y1 = instance.box
            assert 0 <= x0 <= x1 <= image.width and 0 <= y0 <= y1 <= image.height


@FUZZ
@given(
    codec=st.sampled_from(sorted(decodable_codecs())),
    width=st.integers(1, 256),
    height=st.integers(1, 256),
    blob=st.binary(min_size=1, max_size=2048),
    data=st.data(),
)
def test_random_bytes_under_every_codec_fail_alone_and_clearly(codec, width, height, blob, data):
    regions = None
    if data.draw(st.booleans()):
        regions = regions_for(width, height, data.draw(st.sampled_from([8, 16, 32])), data)
    image = ImagePayload(codec=codec, width=width, height=height, data=blob, regions=regions)
    assert_clear_error_or_served(served(image), image)


@FUZZ
@given(
    codec=st.sampled_from(sorted(STILL)),
    width=st.integers(1, 96),
    height=st.integers(1, 96),
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=6),
)
def test_flipped_bytes_in_valid_images_fail_alone_and_clearly(codec, width, height, flips):
    data = bytearray(encoded(codec, width, height))
    for where, value in flips:
        data[where % len(data)] = value
    image = ImagePayload(codec=codec, width=width, height=height, data=bytes(data))
    outcome = served(image)
    assert_clear_error_or_served(outcome, image)


@settings(max_examples=60, deadline=None)
@given(
    codec=st.sampled_from(sorted(STILL)),
    width=st.integers(1, 300),
    height=st.integers(1, 300),
)
def test_header_reader_reads_what_opencv_wrote(codec, width, height):
    assert image_header_size(codec, encoded(codec, width, height)) == (width, height)


@settings(max_examples=100, deadline=None)
@given(claimed=st.tuples(st.integers(0, 65535), st.integers(0, 65535)))
def test_a_header_that_lies_about_its_size_is_refused_before_decoding(claimed):
    declared = (64, 48)
    data = bytearray(encoded("jpeg", *declared))
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", claimed[1], claimed[0])
    image = ImagePayload(codec="jpeg", width=64, height=48, data=bytes(data))
    if claimed == declared:
        check_image_header(image)
    else:
        with pytest.raises(ImageHeaderError, match=f"announces {claimed[0]}x{claimed[1]}"):
            check_image_header(image)


@pytest.mark.parametrize(
    ("codec", "data"),
    [("jpeg", jpeg_bomb(40000, 30000)), ("jpeg", jpeg_bomb(20000, 20000)),
     ("png", png_claiming(8192, 8192)), ("png", png_claiming(0, 0))],
)  # fmt: skip
def test_decompression_bombs_are_refused_from_the_header_alone(codec, data, monkeypatch):
    """Refused without decoding (OpenCV would spend seconds and gigabytes on these): no decoder
    runs, and the check allocates no more than the payload's size."""
    import tracemalloc

    import cv2

    def no_decoding(*args, **kwargs):
        raise AssertionError("the header check decoded the image")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    image = ImagePayload(codec=codec, width=64, height=48, data=data)
    tracemalloc.start()
    try:
        with pytest.raises(ImageHeaderError, match="announces"):
            check_image_header(image)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1024 * 1024 + len(data)


def tiled_payload(codec: str, width: int, height: int, layer: bytes) -> ImagePayload:
    """A tiled payload of one layer holding ``layer``, for a width x height frame in 16-px tiles."""
    tiles = np.zeros((-(-height // 16), -(-width // 16)), np.uint8)
    data = b"EIT1" + bytes([1]) + struct.pack("<BBI", 0, 1, len(layer)) + layer
    layout = RegionLayout(tile_size=16, tiles=tiles)
    return ImagePayload(codec=codec, width=width, height=height, data=data, regions=layout)


def test_a_tiled_payload_with_a_bomb_layer_is_refused():
    image = tiled_payload("jpeg-tiles", 64, 48, jpeg_bomb(40000, 30000))
    with pytest.raises(ImageHeaderError, match="layer 0 announces 40000x30000"):
        check_image_header(image)


@pytest.mark.skipif("jpeg-tiles" not in decodable_codecs(), reason="no tiled codecs")
@pytest.mark.parametrize("codec", ["jpeg-tiles", "webp-tiles"])
def test_real_tiled_payloads_pass_the_header_check(codec):
    from edgeis.encoding.tiled import TiledEncoder

    image = np.random.default_rng(1).integers(0, 255, (100, 130, 3), dtype=np.uint8)
    encoder = TiledEncoder(codec=codec)
    size = encoder.config.tile_size
    tiles = np.random.default_rng(2).integers(0, 4, (-(-100 // size), -(-130 // size)))
    payload = encoder.encode(image, RegionLayout(tile_size=size, tiles=tiles.astype(np.uint8)))
    check_image_header(payload)
    assert decode_image(payload).shape == (100, 130, 3)


def test_zero_size_and_oversized_images_are_refused_when_built():
    for width, height in [(0, 10), (10, 0), (8193, 10), (-1, 5)]:
        with pytest.raises(InvalidField, match=r"out of range 1\.\.8192"):
            ImagePayload(codec="png", width=width, height=height, data=b"x")


@settings(max_examples=80, deadline=None)
@given(rows=st.integers(-3, 2000), cols=st.integers(-3, 2000), blob=st.binary(max_size=64))
def test_hostile_tile_grids_raise_only_protocol_errors(rows, cols, blob):
    wire = {"ts": 16, "tiles": {"r": rows, "c": cols, "d": blob}}
    try:
        layout = RegionLayout.from_wire(wire)
    except InvalidField as error:
        assert "tiles" in str(error)
    else:
        assert layout.tiles.shape == (rows, cols) and layout.tiles.max(initial=0) <= 3


hostile_rings = st.lists(
    st.integers(3, 40).flatmap(
        lambda n: arrays(np.int32, (n, 2), elements=st.integers(-65535, 65535))
    ),
    max_size=6,
)


@settings(max_examples=150, deadline=None)
@given(rings=hostile_rings, height=st.integers(1, 64), width=st.integers(1, 64))
def test_the_device_rasterises_any_valid_ring_set_into_its_frame(rings, height, width):
    mask = rings_to_mask(rings, height, width)
    assert mask.shape == (height, width) and mask.dtype == bool


def test_decode_image_checks_the_declared_size_too():
    data = encoded("png", 20, 10)
    with pytest.raises(CodecError, match="declares 21x10"):
        decode_image(ImagePayload(codec="png", width=21, height=10, data=data))


@st.composite
def tiled_containers(draw: st.DrawFn) -> ImagePayload:
    """A tiled payload with a well-formed container and hostile layers (levels, scales, sizes)."""
    codec = draw(st.sampled_from(["jpeg-tiles", "webp-tiles"]))
    width, height = draw(st.integers(1, 80)), draw(st.integers(1, 80))
    size = draw(st.sampled_from([8, 16, 32]))
    shape = (-(-height // size), -(-width // size))
    tiles = draw(arrays(np.uint8, shape, elements=st.integers(0, 3)))
    heads, bodies = [], []
    for _ in range(draw(st.integers(0, 4))):
        if draw(st.booleans()):
            w, h = draw(st.integers(1, 120)), draw(st.integers(1, 120))
            body = encoded("jpeg" if codec == "jpeg-tiles" else "webp", w, h)
        else:
            body = draw(st.binary(max_size=64))
        length = len(body) if draw(st.booleans()) else draw(st.integers(0, 2**32 - 1))
        heads.append(
            struct.pack("<BBI", draw(st.integers(0, 255)), draw(st.integers(0, 3)), length)
        )
        bodies.append(body)
    data = b"EIT1" + bytes([len(heads)]) + b"".join(heads) + b"".join(bodies)
    layout = RegionLayout(tile_size=size, tiles=tiles)
    return ImagePayload(codec=codec, width=width, height=height, data=data, regions=layout)


@pytest.mark.skipif("jpeg-tiles" not in decodable_codecs(), reason="no tiled codecs")
@FUZZ
@given(image=tiled_containers())
def test_hostile_tiled_layers_fail_alone_and_clearly(image):
    assert_clear_error_or_served(served(image), image)
