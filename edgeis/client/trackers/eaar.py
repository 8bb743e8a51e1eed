"""``eaar``: EAAR-style transfer: the block motion vectors of an object's region shift its mask.

EAAR (edge-assisted AR) reuses the encoder's motion vectors: each 16 x 16 block of the frame has
one translation to where it best matches in the next frame. The object's mask moves by the
median vector of the blocks it covers; it never rotates, scales or deforms.

Block matching here is a sum of squared differences search (``cv2.matchTemplate``) on a half-
resolution grey image, as an encoder's motion search would do.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeis.client.interfaces import TransferMethod
from edgeis.client.trackers.replay import ObjectState, ReplayTracker, shift_scale_mask

BLOCK_PX = 16  # full-resolution block side, as H.264 macroblocks
SEARCH_PX = 32  # full-resolution search range each way
MIN_BLOCK_COVER = 0.5  # a block belongs to the object when half of it is in the mask
MIN_BLOCK_TEXTURE = 4.0  # grey std below which a block's vector is meaningless


def block_motion(
    prev: np.ndarray, cur: np.ndarray, mask: np.ndarray, block: int, search: int
) -> np.ndarray:
    """(N, 2) float32 (dx, dy) pixels: motion of the textured blocks of ``prev`` inside ``mask``.

    prev, cur: (H, W) uint8 grey; mask: (H, W) float32 on ``prev``. A block's vector points to
    its best SSD match in ``cur`` within +-``search`` pixels.
    """
    h, w = prev.shape
    vectors = []
    ys, xs = np.nonzero(mask >= 0.5)
    if len(xs) == 0:
        return np.zeros((0, 2), np.float32)
    x_lo, x_hi = xs.min() // block * block, xs.max() // block * block
    y_lo, y_hi = ys.min() // block * block, ys.max() // block * block
    for y in range(y_lo, y_hi + 1, block):
        for x in range(x_lo, x_hi + 1, block):
            if y + block > h or x + block > w:
                continue
            if mask[y : y + block, x : x + block].mean() < MIN_BLOCK_COVER:
                continue
            patch = prev[y : y + block, x : x + block]
            if patch.std() < MIN_BLOCK_TEXTURE:
                continue
            sx0, sy0 = max(0, x - search), max(0, y - search)
            sx1, sy1 = min(w, x + block + search), min(h, y + block + search)
            scores = cv2.matchTemplate(cur[sy0:sy1, sx0:sx1], patch, cv2.TM_SQDIFF)
            _, _, (bx, by), _ = cv2.minMaxLoc(scores)
            vectors.append((sx0 + bx - x, sy0 + by - y))
    return np.array(vectors, np.float32).reshape(-1, 2)


class MotionVectorTracker(ReplayTracker):
    """Shifts each mask by the median block motion vector of its region, frame to frame."""

    name = "eaar"
    method = TransferMethod.MOTION_VECTORS

    def __init__(self) -> None:
        super().__init__()
        self._half: tuple[np.ndarray, np.ndarray] | None = None

    def _prepare(self, prev: np.ndarray, cur: np.ndarray) -> None:
        self._half = (
            cv2.resize(prev, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA),
            cv2.resize(cur, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA),
        )

    def _step(self, obj: ObjectState, prev: np.ndarray, cur: np.ndarray) -> ObjectState:
        assert self._half is not None
        half_prev, half_cur = self._half
        half_mask = cv2.resize(obj.mask, half_prev.shape[::-1], interpolation=cv2.INTER_AREA)
        vectors = block_motion(half_prev, half_cur, half_mask, BLOCK_PX // 2, SEARCH_PX // 2)
        if len(vectors) == 0:
            return obj  # no textured block: the mask stays
        dx, dy = (np.median(vectors, axis=0) * 2.0).tolist()
        obj.mask = shift_scale_mask(obj.mask, (0.0, 0.0), (dx, dy), 1.0)
        return obj
