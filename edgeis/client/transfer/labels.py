"""Mask geometry the tracker labels features with: instance labels, contour bands, the inner
core where a feature's LK window sees only the object, and whether a mask is cut by the border.

Labels: 0 background, k > 0 instance k, ``map.AMBIGUOUS`` on a band around every contour
(a feature there may belong to either side).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from edgeis.client.interfaces import TrackedMask
from edgeis.client.vo.features import LK_SCALE, LK_WINDOW
from edgeis.client.vo.map import AMBIGUOUS

CONTOUR_BAND_PX = 3  # features this close to a mask contour are neither object nor background
# An LK window this close to the contour sees the edge (the window is at LK_SCALE).
CORE_MARGIN_PX = int(LK_WINDOW[0] / LK_SCALE) // 2 + 1


def pixel_indices(xy: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(N, 2) int (column, row) of (N, 2) float pixels ``xy``, rounded and clipped into an image
    of ``shape`` (H, W, ...)."""
    h, w = shape[:2]
    return np.clip(np.round(xy).astype(int), 0, [w - 1, h - 1])


def padded_box(mask: np.ndarray, pad: int) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixel box (end exclusive) of (H, W) ``mask``'s non-zero pixels grown by
    ``pad`` on each side and clipped to the image; None for an empty mask."""
    u8 = mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8)
    x, y, bw, bh = cv2.boundingRect(u8)  # of the non-zero pixels; all 0 when there are none
    if bw == 0:
        return None
    h, w = mask.shape
    return max(0, x - pad), max(0, y - pad), min(w, x + bw + pad), min(h, y + bh + pad)


def label_image(masks: Sequence[TrackedMask], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int32: instance id inside each eroded mask, AMBIGUOUS on contours, 0 elsewhere."""
    labels = np.zeros(shape, np.int32)
    kernel = np.ones((2 * CONTOUR_BAND_PX + 1,) * 2, np.uint8)
    band = np.zeros(shape, bool)
    for m in masks:
        u8 = m.mask.astype(np.uint8)
        inner = cv2.erode(u8, kernel).astype(bool)
        band |= cv2.dilate(u8, kernel).astype(bool) & ~inner
        labels[inner] = m.instance_id
    labels[band & (labels == 0)] = AMBIGUOUS
    return labels


def label_points(masks: Sequence[TrackedMask], xy: np.ndarray) -> np.ndarray:
    """(N,) int32 labels of (N, 2) pixels, as ``label_image`` would give them, computed only in
    each mask's bounding box (a few features need no full-image morphology)."""
    labels = np.zeros(len(xy), np.int32)
    if not len(xy) or not masks:
        return labels
    h, w = masks[0].mask.shape
    px = pixel_indices(xy, (h, w))
    band = np.zeros(len(xy), bool)
    kernel = np.ones((2 * CONTOUR_BAND_PX + 1,) * 2, np.uint8)
    pad = CONTOUR_BAND_PX + 1
    for m in masks:
        box = padded_box(m.mask, pad)
        if box is None:
            continue
        x0, y0, x1, y1 = box
        near = (px[:, 0] >= x0) & (px[:, 0] < x1) & (px[:, 1] >= y0) & (px[:, 1] < y1)
        if not near.any():
            continue
        crop = m.mask[y0:y1, x0:x1].astype(np.uint8)
        inner = cv2.erode(crop, kernel, borderType=cv2.BORDER_REPLICATE).astype(bool)
        ring = cv2.dilate(crop, kernel).astype(bool) & ~inner
        u, v = px[near, 0] - x0, px[near, 1] - y0
        idx = np.nonzero(near)[0]
        labels[idx[inner[v, u]]] = m.instance_id
        band[idx[ring[v, u]]] = True
    labels[band & (labels == 0)] = AMBIGUOUS
    return labels


def core_mask(mask: np.ndarray) -> np.ndarray:
    """(H, W) uint8, non-zero where (H, W) bool ``mask`` is at least CORE_MARGIN_PX inside."""
    kernel = np.ones((2 * CORE_MARGIN_PX + 1,) * 2, np.uint8)
    return cv2.erode(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_REPLICATE)


def touches_border(mask: np.ndarray) -> bool:
    """Whether (H, W) bool ``mask`` has a pixel in the image's outer rows or columns."""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
