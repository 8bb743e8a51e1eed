"""Frame encoders by name: what the device runs to turn a frame and its layout into a payload.

Encoder names (``ENCODERS``) and the codec each puts on the wire:

* ``jpeg``, ``webp``, ``png``: the whole frame at one quality (``still.StillEncoder``);
* ``jpeg-lowpass``: background and static-object tiles blurred (Gaussian, sigma per level)
  before one whole-frame JPEG, wire codec ``jpeg`` (any JPEG decoder reads it);
* ``jpeg-tiles``, ``webp-tiles``: per-level atlases (``tiled``);
* ``hevc``, ``hevc-roi``: one libx265 intra picture, uniform or with per-region QP (``hevc``).

Every encoder attaches the frame's RegionLayout when it is given one, so the tile map travels
with the frame whatever the codec.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from edgeis.encoding.config import LEVEL_OF_CLASS, LOW, MEDIUM, EncodingConfig
from edgeis.encoding.hevc import HEVC_CODECS, HevcEncoder
from edgeis.encoding.partition import tile_pixels
from edgeis.encoding.still import STILL_CODECS, StillEncoder
from edgeis.encoding.tiled import TILED_CODECS, TiledEncoder
from edgeis.protocol import ImagePayload, RegionLayout

LOWPASS_SIGMA_PX = {LOW: 2.0, MEDIUM: 1.0}
"""Gaussian sigma (pixels) of ``jpeg-lowpass`` per quality level; high tiles are untouched."""

ENCODERS: tuple[str, ...] = (*STILL_CODECS, "jpeg-lowpass", *TILED_CODECS, *HEVC_CODECS)
REGION_ENCODERS: tuple[str, ...] = ("jpeg-lowpass", *TILED_CODECS, "hevc-roi")
"""Encoders whose quality differs by region (they need the layout)."""


class FrameEncoder(Protocol):
    """Turns an (H, W, 3) uint8 BGR frame and its layout into a payload."""

    name: str

    def encode(self, image: np.ndarray, layout: RegionLayout | None) -> ImagePayload: ...


def _with_layout(payload: ImagePayload, layout: RegionLayout | None) -> ImagePayload:
    if layout is None or payload.regions is not None:
        return payload
    return dataclasses.replace(payload, regions=layout)


@dataclass(frozen=True)
class WholeFrameEncoder:
    """A StillEncoder or uniform HevcEncoder that passes the layout along."""

    name: str
    inner: StillEncoder | HevcEncoder

    def encode(self, image: np.ndarray, layout: RegionLayout | None) -> ImagePayload:
        return _with_layout(self.inner.encode(image), layout)


@dataclass(frozen=True)
class LowPassEncoder:
    """``jpeg-lowpass``: lower levels blurred, then one JPEG at ``quality``."""

    quality: int = 90
    name: str = "jpeg-lowpass"

    def encode(self, image: np.ndarray, layout: RegionLayout | None) -> ImagePayload:
        if layout is None:
            raise ValueError("jpeg-lowpass needs the frame's region layout")
        shape = image.shape[:2]
        levels = tile_pixels(
            np.vectorize(LEVEL_OF_CLASS.__getitem__, otypes=[np.uint8])(layout.tiles),
            layout.tile_size,
            shape,
        )
        out = image.copy()
        for level, sigma in LOWPASS_SIGMA_PX.items():
            where = levels == level
            if where.any():
                out[where] = cv2.GaussianBlur(image, (0, 0), sigma)[where]
        payload = StillEncoder(codec="jpeg", quality=self.quality).encode(out)
        return _with_layout(payload, layout)


@dataclass(frozen=True)
class RegionEncoder:
    """A TiledEncoder or region HevcEncoder under its name."""

    name: str
    inner: TiledEncoder | HevcEncoder

    def encode(self, image: np.ndarray, layout: RegionLayout | None) -> ImagePayload:
        if layout is None:
            raise ValueError(f"{self.name} needs the frame's region layout")
        return self.inner.encode(image, layout)


def build_encoder(
    name: str, config: EncodingConfig | None = None, *, quality: int = 90
) -> FrameEncoder:
    """The encoder called ``name`` (one of ENCODERS). quality: the whole-frame still codecs'
    and ``jpeg-lowpass``'s 1..100; config: the region codecs' levels and the HEVC CRF."""
    config = config or EncodingConfig()
    if name in STILL_CODECS:
        return WholeFrameEncoder(name, StillEncoder(codec=name, quality=quality))
    if name == "jpeg-lowpass":
        return LowPassEncoder(quality=quality)
    if name in TILED_CODECS:
        return RegionEncoder(name, TiledEncoder(name, config))
    if name == "hevc":
        return WholeFrameEncoder(name, HevcEncoder("hevc", config))
    if name == "hevc-roi":
        return RegionEncoder(name, HevcEncoder("hevc-roi", config))
    raise ValueError(f"unknown encoder {name!r}; known: {ENCODERS}")


__all__ = ["ENCODERS", "REGION_ENCODERS", "FrameEncoder", "build_encoder"]
