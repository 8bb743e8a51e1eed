"""Region-quality encoders: round trips through the server's decoder by name, bytes, errors."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

from edgeis.encoding import atlas
from edgeis.encoding.config import EncodingConfig
from edgeis.encoding.decoders import decodable_codecs, decode_image, register_decoder
from edgeis.encoding.encoders import build_encoder
from edgeis.encoding.errors import CodecError
from edgeis.encoding.partition import RegionObject, partition_tiles, tile_pixels
from edgeis.protocol import ImagePayload, InferRequest, RegionLayout, TileClass
from edgeis.server.inference import BatchInference, InferenceResult

HAVE_AV = importlib.util.find_spec("av") is not None
needs_av = pytest.mark.skipif(not HAVE_AV, reason="PyAV not installed")
REGION_CODECS = ["jpeg-tiles", "webp-tiles", pytest.param("hevc-roi", marks=needs_av)]


def textured_frame(height: int = 160, width: int = 224, seed: int = 0) -> np.ndarray:
    """Noise with structure at several scales: every codec has to spend bits on it."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (height // 8 + 1, width // 8 + 1, 3)).astype(np.float32)
    image = np.kron(coarse, np.ones((8, 8, 1)))[:height, :width]
    image += rng.normal(0, 6, (height, width, 3))
    return np.clip(image, 0, 255).astype(np.uint8)


def layout_with_object(height: int = 160, width: int = 224) -> RegionLayout:
    mask = np.zeros((height, width), bool)
    mask[40:100, 60:140] = True
    tiles = partition_tiles((height, width), [RegionObject(mask=mask)], tile_size=32)
    return RegionLayout(tile_size=32, tiles=tiles)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10 * np.log10(255**2 / max(mse, 1e-9))


def test_region_codecs_are_decodable():
    for name in ("jpeg-tiles", "webp-tiles"):
        assert name in decodable_codecs()
    assert ("hevc-roi" in decodable_codecs()) == HAVE_AV


@pytest.mark.parametrize("name", REGION_CODECS)
def test_region_codec_round_trip_keeps_high_tiles_sharper(name):
    image, layout = textured_frame(), layout_with_object()
    payload = build_encoder(name).encode(image, layout)
    assert payload.codec == name and payload.regions is layout
    decoded = decode_image(payload)
    assert decoded.shape == image.shape and decoded.dtype == np.uint8
    high = tile_pixels(layout.tiles, 32, image.shape[:2]) == TileClass.DYNAMIC_OBJECT
    assert psnr(decoded[high], image[high]) > psnr(decoded[~high], image[~high]) + 3
    assert psnr(decoded[high], image[high]) > 20


@pytest.mark.parametrize("name", REGION_CODECS)
def test_region_codec_is_smaller_than_whole_frame_jpeg_q90(name):
    image, layout = textured_frame(), layout_with_object()
    region = build_encoder(name).encode(image, layout)
    whole = build_encoder("jpeg", quality=90).encode(image, layout)
    assert len(region.data) < 0.6 * len(whole.data)


@pytest.mark.parametrize("name", ["jpeg-tiles", "webp-tiles"])
def test_tiled_codecs_handle_frames_not_a_multiple_of_the_tile(name):
    image = textured_frame(70, 100)
    tiles = np.zeros((3, 4), np.uint8)
    tiles[1, 1:3] = TileClass.STATIC_OBJECT
    tiles[2, 3] = TileClass.NEW_CONTENT
    payload = build_encoder(name).encode(image, RegionLayout(tile_size=32, tiles=tiles))
    decoded = decode_image(payload)
    assert decoded.shape == (70, 100, 3)
    assert psnr(decoded, image) > 15


def test_server_batch_decodes_region_codecs_by_name():
    image, layout = textured_frame(), layout_with_object()
    seen = []

    class Recording:
        name, class_names = "recording", ("background", "box")
        input_sides = (0, 0)

        def segment(self, tasks):
            seen.extend(t.image for t in tasks)
            return [[] for _ in tasks]

    payloads = [build_encoder(n).encode(image, layout) for n in ("jpeg-tiles", "webp-tiles")]
    payloads.append(build_encoder("jpeg-lowpass").encode(image, layout))
    requests = [
        InferRequest(client_id="d", frame_id=i, capture_time_s=0.0, image=payload)
        for i, payload in enumerate(payloads)
    ]
    results = BatchInference(Recording(), contour_epsilon_px=1.0)(requests)
    assert all(isinstance(r, InferenceResult) for r in results)
    assert [im.shape for im in seen] == [image.shape] * 3


def test_lowpass_is_plain_jpeg_and_smaller_than_q90():
    image, layout = textured_frame(), layout_with_object()
    payload = build_encoder("jpeg-lowpass", quality=90).encode(image, layout)
    assert payload.codec == "jpeg" and payload.regions is layout
    whole = build_encoder("jpeg", quality=90).encode(image, None)
    assert len(payload.data) < len(whole.data)
    assert decode_image(payload).shape == image.shape


def test_tiled_decoder_refuses_malformed_payloads():
    image, layout = textured_frame(), layout_with_object()
    good = build_encoder("jpeg-tiles").encode(image, layout)
    with pytest.raises(CodecError, match="needs its region layout"):
        decode_image(dataclasses.replace(good, regions=None))
    with pytest.raises(CodecError, match="does not start with"):
        decode_image(dataclasses.replace(good, data=b"XXXX" + good.data[4:]))
    with pytest.raises(CodecError, match="truncated"):
        decode_image(dataclasses.replace(good, data=good.data[: len(good.data) // 2]))
    other = np.zeros_like(layout.tiles)  # the tile map the data was not coded for
    with pytest.raises(CodecError):
        decode_image(dataclasses.replace(good, regions=RegionLayout(tile_size=32, tiles=other)))
    odd = RegionLayout(tile_size=40, tiles=np.zeros((4, 6), np.uint8))
    with pytest.raises(CodecError, match="multiple of 16"):
        decode_image(dataclasses.replace(good, regions=odd))


def test_register_decoder_adds_a_codec_and_checks_its_name():
    register_decoder("test-gray", lambda p: np.full((p.height, p.width, 3), 7, np.uint8))
    payload = ImagePayload(codec="test-gray", width=5, height=4, data=b"x")
    assert decode_image(payload).shape == (4, 5, 3)
    with pytest.raises(ValueError, match="not a valid name"):
        register_decoder("bad name", lambda p: None)


def test_atlas_pack_unpack_and_rescale():
    rng = np.random.default_rng(1)
    tiles = rng.integers(0, 256, (7, 16, 16, 3)).astype(np.uint8)
    packed = atlas.pack(tiles, cols=3)
    assert packed.shape == (3 * 16, 3 * 16, 3)
    assert np.array_equal(atlas.unpack(packed, 7, 3, 16), tiles)
    flat = np.full((2, 16, 16, 3), 77, np.uint8)
    assert np.array_equal(atlas.double(atlas.halve(flat)), flat)
    two = np.stack([np.full((8, 8, 3), 10, np.uint8), np.full((8, 8, 3), 200, np.uint8)])
    doubled = atlas.double(two)  # no bleeding from one tile into its neighbour in the stack
    assert (doubled[0] == 10).all() and (doubled[1] == 200).all()
    assert atlas.double(atlas.halve(tiles)).shape == tiles.shape
    with pytest.raises(ValueError, match="atlas is"):
        atlas.unpack(packed, 10, 3, 16)


@needs_av
def test_hevc_roi_offsets_reach_the_encoder():
    image = textured_frame()
    size = (5, 7)
    config = EncodingConfig()
    all_high = RegionLayout(tile_size=32, tiles=np.full(size, TileClass.DYNAMIC_OBJECT, np.uint8))
    all_low = RegionLayout(tile_size=32, tiles=np.full(size, TileClass.BACKGROUND, np.uint8))
    mixed = layout_with_object()
    encoder = build_encoder("hevc-roi", config)
    sizes = [len(encoder.encode(image, layout).data) for layout in (all_low, mixed, all_high)]
    assert sizes[0] < sizes[1] < sizes[2]
    uniform = build_encoder("hevc", config).encode(image, None)
    assert uniform.codec == "hevc" and decode_image(uniform).shape == image.shape
    assert abs(len(uniform.data) - sizes[2]) < 0.05 * sizes[2]  # all-high = the base CRF


@needs_av
def test_hevc_decoder_refuses_garbage_and_odd_sizes():
    with pytest.raises(CodecError):
        decode_image(ImagePayload(codec="hevc", width=8, height=8, data=b"\x00\x00\x01garbage"))
    with pytest.raises(CodecError, match="even width and height"):
        build_encoder("hevc").encode(textured_frame(33, 64), None)
