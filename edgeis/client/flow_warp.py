"""Dense optical flow that carries a mask, shared by the baselines and the ``edgeis`` tracker:
grey images (``to_gray``), and DIS flow computed only around one mask (``RoiFlowWarp``).
"""

from __future__ import annotations

import cv2
import numpy as np


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grey of an (H, W, 3) uint8 BGR image (or a grey image unchanged)."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


ROI_MARGIN_PX = 96  # flow is computed this far around an object's mask (largest motion caught)
ROI_MIN_PX = 32  # DIS needs a few patches in each direction
MARGIN_SHARE = 1.0  # the box reaches out as far as the object is large (up to ROI_MARGIN_PX)
FINE_AREA_PX = 100_000  # box area per frame given flow at half resolution (the rest: a quarter)


def mask_box(mask: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixel box (end exclusive) of (H, W) ``mask`` > 0.5 grown by ``margin``
    (at most MARGIN_SHARE of the object's size, at least ROI_MIN_PX) and clipped to the image,
    at least ROI_MIN_PX on each side; None for an empty mask."""
    rect = cv2.boundingRect((mask > 0.5).view(np.uint8))  # of the non-zero pixels
    return None if rect[2] == 0 else grown_box(rect, mask.shape, margin)


def grown_box(
    rect: tuple[int, int, int, int], shape: tuple[int, ...], margin: int
) -> tuple[int, int, int, int]:
    """``mask_box`` of an object whose mask's bounding rectangle is ``rect`` (x, y, w, h; w, h
    > 0) in an image of ``shape`` (H, W)."""
    x, y, bw, bh = rect
    h, w = shape[:2]
    margin = int(np.clip(max(bw, bh) * MARGIN_SHARE, ROI_MIN_PX, margin))
    x0, y0 = max(0, x - margin), max(0, y - margin)
    x1, y1 = min(w, x + bw + margin), min(h, y + bh + margin)
    if x1 - x0 < ROI_MIN_PX:
        x0, x1 = max(0, min(x0, w - ROI_MIN_PX)), min(w, max(x1, ROI_MIN_PX))
    if y1 - y0 < ROI_MIN_PX:
        y0, y1 = max(0, min(y0, h - ROI_MIN_PX)), min(h, max(y1, ROI_MIN_PX))
    return x0, y0, x1, y1


FINE_SCALE = 1  # DIS finest scale of the first FINE_AREA_PX of a frame: half resolution
COARSE_SCALE = 2  # and beyond it: a quarter
# An object whose mask's bounding box is narrower than this (its shorter side) is flowed at full
# resolution (finest scale 0), its box counting four times its area against the frame's budget:
# at half resolution it would span fewer than four of DIS's 8 px patches, too few to follow it.
FULL_RES_SIDE_PX = 64


def _dis(dis: cv2.DISOpticalFlow, finest_scale: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(h, w, 2) float32 DIS flow from (h, w) uint8 ``a`` to ``b`` with its finest pyramid scale
    set to ``finest_scale`` first: OpenCV lowers the scale it keeps whenever an image is too
    small for it (a 64 px box takes scale 2 down to 0), and every later call, however large,
    would then run at that finer scale (a quarter-resolution flow at full resolution, 10x the
    cost)."""
    dis.setFinestScale(finest_scale)
    return dis.calc(a, b, None)


class RoiFlowWarp:
    """Dense DIS flow computed only around one mask: the mask of the previous frame carried to
    the current one, at a cost in proportion to the object's area rather than the image's.

    DIS runs with the ultrafast preset's patches and no variational refinement (which smooths
    the flow across the object's boundary, where the mask needs it sharp) but down to half
    resolution (finest scale 1) for the first FINE_AREA_PX of box area each frame (``new_frame``
    starts the count; a larger box is shrunk to fit, down to half size), at a quarter resolution
    beyond, and at full resolution for an object narrower than FULL_RES_SIDE_PX; on four DAVIS
    clips this carried
    masks better than the "medium" preset at a third of its cost. Where the flow points outside
    the previous image the mask's border value is repeated (an object cut by the image border is
    taken to go on beyond it, so its part coming into view is predicted); inside the image the
    box is wide enough that its rim is background.
    """

    def __init__(self, margin: int | None = None, fine_area_px: int | None = None) -> None:
        """margin: pixels of flow around the mask (default ROI_MARGIN_PX); fine_area_px: box
        area per frame given half-resolution flow (default FINE_AREA_PX)."""
        # One DIS for both resolutions: ``_dis`` sets the finest scale on every call.
        self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        self.margin = ROI_MARGIN_PX if margin is None else margin
        self.fine_area_px = FINE_AREA_PX if fine_area_px is None else fine_area_px
        self._fine_left = self.fine_area_px

    def new_frame(self) -> None:
        """Start a new frame's budget of half-resolution flow."""
        self._fine_left = self.fine_area_px

    def warp(
        self, prev: np.ndarray, cur: np.ndarray, mask: np.ndarray, margin: int | None = None
    ) -> np.ndarray:
        """(H, W) soft (float32) or bool ``mask`` of grey (H, W) uint8 ``prev`` carried to
        ``cur``, as (H, W) float32. margin: pixels of flow around the mask (at most, and by
        default, the warp's own margin)."""
        return self._warp(prev, cur, mask, margin, with_error=False)[0]

    def warp_checked(
        self, prev: np.ndarray, cur: np.ndarray, mask: np.ndarray, margin: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``warp``, and the forward-backward disagreement of its flow: (H, W) float32 px, the
        distance between a pixel of ``cur`` and where the forward flow takes back the point of
        ``prev`` the backward flow gave it (large where the pixel was occluded in ``prev`` or
        the flow is wrong; 0 outside the flow box). The forward flow runs at a quarter
        resolution (finest scale COARSE_SCALE), a third of the cost of the backward one at half
        resolution: the check marks where the flow fails, a few pixels wide, not the boundary
        to the pixel."""
        soft, error = self._warp(prev, cur, mask, margin, with_error=True)
        assert error is not None
        return soft, error

    def _warp(
        self, prev: np.ndarray, cur: np.ndarray, mask: np.ndarray, margin: int | None,
        with_error: bool,
    ) -> tuple[np.ndarray, np.ndarray | None]:  # fmt: skip
        rect = cv2.boundingRect((mask > 0.5).view(np.uint8))
        if rect[2] == 0:
            empty = np.zeros(mask.shape, np.float32)
            return empty, (empty.copy() if with_error else None)
        margin = self.margin if margin is None else min(margin, self.margin)
        x0, y0, x1, y1 = grown_box(rect, mask.shape, margin)
        a = np.ascontiguousarray(cur[y0:y1, x0:x1])
        b = np.ascontiguousarray(prev[y0:y1, x0:x1])
        flow = self._flow(a, b, full=min(rect[2], rect[3]) < FULL_RES_SIDE_PX)
        backward = flow.copy() if with_error else None
        flow[..., 0] += np.arange(x1 - x0, dtype=np.float32)[None, :]
        flow[..., 1] += np.arange(y1 - y0, dtype=np.float32)[:, None]
        out = np.zeros(mask.shape, np.float32)
        # Inside the image the box's rim is background, so repeating the box's border is
        # repeating the image's border where the box reaches it, and 0 elsewhere.
        out[y0:y1, x0:x1] = cv2.remap(
            mask[y0:y1, x0:x1].astype(np.float32), flow, None, cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )  # fmt: skip
        if backward is None:
            return out, None
        forward = _dis(self._dis, COARSE_SCALE, b, a)
        round_trip = backward + cv2.remap(
            forward, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        error = np.zeros(mask.shape, np.float32)
        error[y0:y1, x0:x1] = cv2.magnitude(*cv2.split(round_trip))
        return out, error

    def _flow(self, cur: np.ndarray, prev: np.ndarray, full: bool = False) -> np.ndarray:
        """(h, w, 2) float32 flow from box ``cur`` to box ``prev`` (pixels), within the frame's
        budget: half-resolution DIS on the box while the budget lasts; a box larger than what
        is left is shrunk to fit it first (down to half size), beyond that quarter resolution.
        ``full``: a small object's box, flowed at full resolution whatever is left of the
        budget (FULL_RES_SIDE_PX), which it spends four times its area of."""
        h, w = cur.shape
        area = h * w
        if full:
            self._fine_left = max(0, self._fine_left - 4 * area)
            return _dis(self._dis, 0, cur, prev)
        if area <= self._fine_left:
            self._fine_left -= area
            return _dis(self._dis, FINE_SCALE, cur, prev)
        scale = float(np.sqrt(max(self._fine_left, 0) / area))
        self._fine_left = 0
        if scale < 0.5 or min(h, w) * scale < ROI_MIN_PX:
            return _dis(self._dis, COARSE_SCALE, cur, prev)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        small = _dis(
            self._dis, FINE_SCALE, cv2.resize(cur, size, interpolation=cv2.INTER_AREA),
            cv2.resize(prev, size, interpolation=cv2.INTER_AREA),
        )  # fmt: skip
        flow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        flow[..., 0] *= w / size[0]
        flow[..., 1] *= h / size[1]
        return flow
