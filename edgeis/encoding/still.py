"""Whole-frame still codecs: ``jpeg``, ``png``, ``webp`` (OpenCV's libjpeg-turbo, libpng and
libwebp), the device's plain encoders and the server's decoder for them."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.encoding.errors import CodecError
from edgeis.protocol import ImagePayload

STILL_CODECS: tuple[str, ...] = ("jpeg", "png", "webp")
_EXTENSIONS = {"jpeg": ".jpg", "png": ".png", "webp": ".webp"}
_QUALITY_FLAGS = {"jpeg": cv2.IMWRITE_JPEG_QUALITY, "webp": cv2.IMWRITE_WEBP_QUALITY}


@dataclass(frozen=True, kw_only=True)
class StillEncoder:
    """Whole-frame encoder. codec: one of STILL_CODECS; quality: 1..100 (ignored by png)."""

    codec: str = "jpeg"
    quality: int = 90

    def __post_init__(self) -> None:
        if self.codec not in STILL_CODECS:
            raise ValueError(f"unknown still codec {self.codec!r}; known: {STILL_CODECS}")
        if not 1 <= self.quality <= 100:
            raise ValueError(f"quality must be 1..100, got {self.quality}")

    def encode(self, image: np.ndarray) -> ImagePayload:
        """Encode an (H, W, 3) uint8 BGR image."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise CodecError(f"expected (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
        params = [_QUALITY_FLAGS[self.codec], self.quality] if self.codec in _QUALITY_FLAGS else []
        ok, buffer = cv2.imencode(_EXTENSIONS[self.codec], image, params)
        if not ok:
            raise CodecError(f"OpenCV failed to encode a {image.shape} image as {self.codec}")
        height, width = image.shape[:2]
        return ImagePayload(codec=self.codec, width=width, height=height, data=buffer.tobytes())


def decode_still(payload: ImagePayload) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of a ``jpeg`` / ``png`` / ``webp`` payload; CodecError when the
    data is not a valid image."""
    buffer = np.frombuffer(payload.data, dtype=np.uint8)
    image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    if image is None:
        raise CodecError(f"image data is not a valid {payload.codec} image")
    return image
