"""HEVC intra frames through PyAV's libx265: ``hevc`` (uniform) and ``hevc-roi`` (per region).

Each frame is coded alone (a fresh encoder, one intra picture with its parameter sets), so any
payload decodes by itself. ``hevc-roi`` passes per-region quantiser offsets: FFmpeg's ``addroi``
filter attaches region-of-interest side data, which FFmpeg's libx265 wrapper turns into x265's
per-16-pixel-block ``quantOffsets``. x265 only applies them with adaptive quantisation on, and
the ``ultrafast`` preset turns it off (why a first try changed nothing), so the encoder sets
``aq-mode=1:aq-strength=0``: offsets on, content-adaptive offsets still off.

The level most tiles share is coded at the base CRF (fewest rectangles to describe); the other
levels' rectangles (``partition.tile_rectangles``) carry the QP difference as ``qoffset``
(FFmpeg scales qoffset in [-1, 1] by 51 QP steps for 8-bit video).
"""

from __future__ import annotations

import fractions
from dataclasses import dataclass, field

import numpy as np

from edgeis.encoding.config import LEVEL_OF_CLASS, EncodingConfig
from edgeis.encoding.errors import CodecError
from edgeis.encoding.partition import check_tile_size, tile_rectangles
from edgeis.protocol import ImagePayload, RegionLayout

HEVC_CODECS: tuple[str, ...] = ("hevc", "hevc-roi")
QP_RANGE = 51  # FFmpeg's libx265 wrapper: qoffset * 51 = QP offset (8-bit)
_TIME_BASE = fractions.Fraction(1, 30)


def _av():  # imported where a frame is coded (PyAV loads FFmpeg)
    try:
        import av
    except ImportError:
        raise CodecError("hevc codecs need PyAV (package 'av', an edgeis dependency)") from None
    return av


@dataclass(frozen=True)
class HevcEncoder:
    """Encodes an (H, W, 3) uint8 BGR frame (even width and height) as one HEVC intra picture.

    codec: "hevc" (the whole frame at ``config.hevc_crf``) or "hevc-roi" (per-level QP offsets
    from the layout).
    """

    codec: str = "hevc-roi"
    config: EncodingConfig = field(default_factory=EncodingConfig)

    def __post_init__(self) -> None:
        if self.codec not in HEVC_CODECS:
            raise ValueError(f"unknown hevc codec {self.codec!r}; known: {HEVC_CODECS}")
        if self.codec == "hevc-roi":
            check_tile_size(self.config.tile_size, "hevc")

    def encode(self, image: np.ndarray, layout: RegionLayout | None = None) -> ImagePayload:
        """The payload of ``image``; ``hevc-roi`` needs ``layout``, which travels with it."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise CodecError(f"expected (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
        height, width = image.shape[:2]
        if width % 2 or height % 2:
            raise CodecError(f"hevc (4:2:0) needs even width and height, got {width}x{height}")
        av = _av()
        frame = av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format="yuv420p")
        crf = self.config.hevc_crf
        if self.codec == "hevc-roi":
            if layout is None:
                raise CodecError("hevc-roi needs the frame's region layout")
            frame, crf = self._with_offsets(av, frame, layout, (height, width))
        context = av.CodecContext.create("libx265", "w")
        context.width, context.height, context.pix_fmt = width, height, "yuv420p"
        context.time_base = _TIME_BASE
        context.options = {
            "preset": self.config.hevc_preset,
            "x265-params": f"log-level=error:crf={crf}:aq-mode=1:aq-strength=0:frame-threads=1",
        }
        packets = [*context.encode(frame), *context.encode(None)]
        data = b"".join(bytes(packet) for packet in packets)
        if not data:
            raise CodecError("libx265 produced no data")
        regions = layout if self.codec == "hevc-roi" else None
        return ImagePayload(
            codec=self.codec, width=width, height=height, data=data, regions=regions
        )

    def _with_offsets(self, av, frame, layout: RegionLayout, shape: tuple[int, int]):
        """(frame with ROI side data, base CRF)."""
        levels = np.vectorize(LEVEL_OF_CLASS.__getitem__, otypes=[np.int64])(layout.tiles)
        counts = {int(v): int((levels == v).sum()) for v in np.unique(levels)}
        base = max(counts, key=lambda level: (counts[level], -level))
        base_dqp = self.config.hevc_dqp(base)
        graph = av.filter.Graph()
        height, width = shape
        node = graph.add_buffer(width=width, height=height, format="yuv420p", time_base=_TIME_BASE)
        for level in counts:
            offset = self.config.hevc_dqp(level) - base_dqp
            if level == base or offset == 0:
                continue
            for x, y, w, h in tile_rectangles(levels == level, layout.tile_size, shape):
                roi = graph.add("addroi", f"x={x}:y={y}:w={w}:h={h}:qoffset={offset / QP_RANGE}")
                node.link_to(roi)
                node = roi
        sink = graph.add("buffersink")
        node.link_to(sink)
        graph.configure()
        graph.push(frame)
        return graph.pull(), min(51, self.config.hevc_crf + base_dqp)


def decode_hevc(payload: ImagePayload) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of an ``hevc`` / ``hevc-roi`` payload (one intra picture)."""
    av = _av()
    try:
        context = av.CodecContext.create("hevc", "r")
        pictures = [*context.decode(av.Packet(payload.data)), *context.decode(None)]
    except av.FFmpegError as error:
        raise CodecError(f"hevc data does not decode: {error}") from None
    if len(pictures) != 1:
        raise CodecError(f"hevc data holds {len(pictures)} pictures, expected 1")
    return pictures[0].to_ndarray(format="bgr24")
