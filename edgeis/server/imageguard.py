"""Image header checks done before any decoder runs: the cure for decompression bombs.

A request declares its image's width and height (bounded by the server's limits), but the
decoder trusts the bytes, not the declaration: a 600-byte JPEG whose frame header says
20000x20000 makes OpenCV allocate 1.2 GB and spend seconds of the model thread (measured), and a
200 KB PNG inflates to 200 MB. ``check_image_header`` reads the size the bytes themselves announce
(JPEG SOF, PNG IHDR, WebP VP8/VP8L/VP8X) and refuses the frame unless it equals the declared size,
so a decoder never allocates more than ``declared width x height x channels``; for the tiled
region codecs (``jpeg-tiles``, ``webp-tiles``), each layer's header must announce at most the
padded frame its region layout describes.

The size is not the only cost: a progressive JPEG is decoded once per scan, and a file of
thousands of tiny scans (a few bytes each) whose header truthfully says 640x480 costs its decoder
seconds. So a JPEG's segments are walked to the end (skipping each scan's entropy-coded data with
one regular-expression search) and one with more than ``MAX_JPEG_SCANS`` scans, or more than
``MAX_JPEG_SEGMENTS_TOTAL`` segments, is refused before any decoder sees it (``ImageTooCostly``).
Encoders write 1 scan (baseline) or about 10 (progressive). ``check_image_header`` returns the
image's decode cost in pixel-scans, for the server's per-client decode budget.

It reads headers and segment markers only (at most ``MAX_JPEG_SEGMENTS_TOTAL`` Python steps), so
it runs on the event loop. Codecs it does not know pass through unchecked: whoever registers a new
decoder in ``edgeis.encoding.decoders`` should add its header reader here. HEVC (``hevc``,
``hevc-roi``) is not read: its size sits in the SPS behind emulation-prevention bytes and
Exp-Golomb fields, so a stream can still make PyAV allocate one picture of whatever size the SPS
claims before ``decode_image`` compares it with the declaration (a bounded cost: one picture per
request).
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable

from edgeis.protocol import ImagePayload

MAX_JPEG_SEGMENTS = 64
"""JPEG segments read before the frame header must have appeared (encoders write < 20)."""
MAX_JPEG_SCANS = 64
"""Scans a JPEG may have (baseline: 1 or one per component; libjpeg's progressive script: 10)."""
MAX_JPEG_SEGMENTS_TOTAL = 512
"""Segments of all kinds a JPEG may have (each scan usually comes with a table or two)."""

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Start-of-frame markers: C0..CF except DHT (C4), JPG (C8) and DAC (CC).
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}
_JPEG_SOS, _JPEG_EOI = 0xDA, 0xD9
# In entropy-coded data 0xFF is followed by 0x00 (stuffing), 0xD0-0xD7 (restart) or 0xFF (fill):
# anything else starts the next segment.
_JPEG_NEXT_MARKER = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")


class ImageHeaderError(ValueError):
    """The image's own header is unreadable or announces another size; the message says which."""


class ImageTooCostly(ImageHeaderError):
    """The image is well formed but would cost its decoder too much (too many JPEG scans)."""


def _jpeg_size(data: bytes) -> tuple[int, int, int]:
    return jpeg_layout(data)


def jpeg_layout(data: bytes) -> tuple[int, int, int]:
    """(width, height, scans) of a JPEG: its frame header's size and the scans it holds.

    Raises ImageHeaderError for an unreadable header, ImageTooCostly past ``MAX_JPEG_SCANS``
    scans or ``MAX_JPEG_SEGMENTS_TOTAL`` segments. Data after the last scan is left to the decoder.
    """
    if data[:2] != b"\xff\xd8":
        raise ImageHeaderError("not a JPEG (no start-of-image marker)")
    pos, size, scans = 2, None, 0
    for segment in range(MAX_JPEG_SEGMENTS_TOTAL):
        if size is None and segment >= MAX_JPEG_SEGMENTS:
            raise ImageHeaderError(
                f"JPEG has no frame header in its first {MAX_JPEG_SEGMENTS} segments"
            )
        while data[pos : pos + 2] == b"\xff\xff":
            pos += 1  # fill bytes before a marker
        if size is not None and pos + 2 > len(data):
            return (*size, scans)  # truncated after the frame header: the decoder says so
        if pos + 2 > len(data) or data[pos] != 0xFF:
            raise ImageHeaderError(f"JPEG marker expected at byte {pos}")
        marker = data[pos + 1]
        pos += 2
        if marker in _JPEG_STANDALONE:
            continue
        if marker == _JPEG_EOI or (marker == _JPEG_SOS and size is None):
            if size is None:
                raise ImageHeaderError("JPEG has no frame header before its scan data")
            return (*size, scans)
        if pos + 2 > len(data):
            raise ImageHeaderError("JPEG is truncated inside a segment header")
        (length,) = struct.unpack_from(">H", data, pos)
        if length < 2:
            raise ImageHeaderError(f"JPEG segment at byte {pos} has length {length}")
        if marker in _JPEG_SOF and size is None:
            if pos + 7 > len(data):
                raise ImageHeaderError("JPEG frame header is truncated")
            height, width = struct.unpack_from(">HH", data, pos + 3)
            size = (width, height)
        pos += length
        if marker == _JPEG_SOS:
            scans += 1
            if scans > MAX_JPEG_SCANS:
                raise ImageTooCostly(f"JPEG has more than {MAX_JPEG_SCANS} scans")
            found = _JPEG_NEXT_MARKER.search(data, pos)
            if found is None:
                return (*size, scans)  # type: ignore[misc]
            pos = found.start()
    raise ImageTooCostly(f"JPEG has more than {MAX_JPEG_SEGMENTS_TOTAL} segments")


def _png_size(data: bytes) -> tuple[int, int, int]:
    if data[:8] != _PNG_SIGNATURE:
        raise ImageHeaderError("not a PNG (bad signature)")
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise ImageHeaderError("PNG does not start with an IHDR chunk")
    width, height = struct.unpack_from(">II", data, 16)
    return width, height, 1


def _webp_size(data: bytes) -> tuple[int, int, int]:
    if len(data) < 30 or data[:4] != b"RIFF" or data[8:12] != b"WEBP":
        raise ImageHeaderError("not a WebP (no RIFF/WEBP header)")
    chunk = data[12:16]
    if chunk == b"VP8 ":
        if data[23:26] != b"\x9d\x01\x2a":
            raise ImageHeaderError("WebP VP8 frame has no start code")
        width, height = struct.unpack_from("<HH", data, 26)
        return width & 0x3FFF, height & 0x3FFF, 1
    if chunk == b"VP8L":
        if data[20] != 0x2F:
            raise ImageHeaderError("WebP VP8L stream has no signature")
        (bits,) = struct.unpack_from("<I", data, 21)
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, 1
    if chunk == b"VP8X":
        width = int.from_bytes(data[24:27], "little") + 1
        height = int.from_bytes(data[27:30], "little") + 1
        return width, height, 1
    raise ImageHeaderError(f"WebP chunk {chunk!r} is not VP8, VP8L or VP8X")


HEADER_READERS: dict[str, Callable[[bytes], tuple[int, int, int]]] = {
    "jpeg": _jpeg_size,
    "png": _png_size,
    "webp": _webp_size,
}
"""Codec name -> reader of the (width, height) in pixels the image's own header announces and
the passes its decoder makes over them (a JPEG's scans; 1 for the others)."""

# Region-quality tiled codecs (edgeis.encoding.tiled): MAGIC, a layer count, per layer
# (level, scale, length), then the layers' images, each an atlas of whole tiles.
_TILED_LAYER_CODEC = {"jpeg-tiles": "jpeg", "webp-tiles": "webp"}
_TILED_MAGIC = b"EIT1"
_TILED_HEAD = struct.Struct("<4sB")
_TILED_LAYER = struct.Struct("<BBI")


def image_header_size(codec: str, data: bytes) -> tuple[int, int] | None:
    """(width, height) pixels the header of ``data`` announces; None for a codec not known here.

    Raises ImageHeaderError when the header cannot be read (ImageTooCostly past the JPEG bounds).
    """
    layout = _header_layout(codec, data)
    return None if layout is None else layout[:2]


def _header_layout(codec: str, data: bytes) -> tuple[int, int, int] | None:
    reader = HEADER_READERS.get(codec)
    if reader is None:
        return None
    try:
        return reader(data)
    except ImageHeaderError as error:
        kind = type(error)
        raise kind(f"image data is not a valid {codec} image ({error})") from None
    except (struct.error, IndexError):
        raise ImageHeaderError(f"image data is not a valid {codec} image (truncated)") from None


def _check_tiled(image: ImagePayload) -> int:
    """Each layer of a tiled payload must announce at most the padded frame's size; returns the
    layers' decode cost, pixel-scans."""
    data, layout = image.data, image.regions
    fallback = image.width * image.height
    if layout is None or len(data) < _TILED_HEAD.size:
        return fallback  # the decoder refuses it without decoding anything
    magic, count = _TILED_HEAD.unpack_from(data)
    offset = _TILED_HEAD.size + count * _TILED_LAYER.size
    if magic != _TILED_MAGIC or len(data) < offset:
        return fallback
    cost = 0
    rows, cols = layout.tiles.shape
    limit = (cols * layout.tile_size, rows * layout.tile_size)
    layer_codec = _TILED_LAYER_CODEC[image.codec]
    for index in range(count):
        _, _, length = _TILED_LAYER.unpack_from(data, _TILED_HEAD.size + index * _TILED_LAYER.size)
        body = data[offset : offset + length]
        offset += length
        width, height, passes = _header_layout(layer_codec, body) or (*limit, 1)
        if width > limit[0] or height > limit[1]:
            raise ImageHeaderError(
                f"{image.codec} layer {index} announces {width}x{height} pixels, more than the "
                f"{limit[0]}x{limit[1]} its region layout allows"
            )
        cost += width * height * passes
    return max(cost, 1)


def check_image_header(image: ImagePayload) -> int:
    """Refuse ``image`` unless the sizes its data announces fit what it declares and its decode
    cost is bounded; returns that cost, pixel-scans (pixels x decoder passes).

    A still image's header must announce exactly ``width`` x ``height``; each layer of a tiled
    image at most its region layout's padded size. Codecs not known here pass unchecked (their
    cost counted as one pass over the declared size). Raises ImageHeaderError saying what the
    header holds, or ImageTooCostly.
    """
    if image.codec in _TILED_LAYER_CODEC:
        return _check_tiled(image)
    layout = _header_layout(image.codec, image.data)
    if layout is None:
        return image.width * image.height
    width, height, passes = layout
    if (width, height) != (image.width, image.height):
        raise ImageHeaderError(
            f"{image.codec} header announces {width}x{height} but the payload declares "
            f"{image.width}x{image.height}"
        )
    return width * height * max(passes, 1)
