"""Corners spread over the image by grid bucketing, and pyramidal Lucas-Kanade tracking of them
frame to frame.

Corners are ORB's (FAST-9 on the full-resolution image, ranked by corner response), without
ORB's pyramid, orientation and descriptors, which cost several times more than the FAST pass.
Frame-to-frame ORB descriptor matching kept only about half of the features at 5 px of motion on
the synthetic scenes (a feature lives ~2 frames), too few to carry an object over 10 frames; LK
keeps most of them, so tracks are extended by LK and FAST supplies new corners where tracks are
missing."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.configspec import check_settings, setting

LK_SCALE = 0.5  # LK runs on the image at half resolution (``lk_image``)
LK_WINDOW = (9, 9)  # at LK_SCALE: 18 x 18 full-resolution pixels
LK_LEVELS = 2
LK_FINE_WINDOW = (9, 9)  # the full-resolution refinement
LK_ITERATIONS = 10
LK_FORWARD_BACKWARD_PX = 1.0


@dataclass(frozen=True)
class FeatureParams:
    """How many corners the VO keeps, and where (the ``[vo.features]`` table)."""

    target: int = setting(400, min=1, help="features kept per image")
    grid: tuple[int, int] = setting(
        (10, 8), metavar="N", help="(columns, rows) of the buckets the features are spread over"
    )
    fast_threshold: int = setting(12, min=1, max=255, help="FAST corner threshold")

    def __post_init__(self) -> None:
        check_settings(self)
        if min(self.grid) < 1:
            raise ValueError(f"grid must be at least 1 x 1, got {self.grid}")


class FastCornerDetector:
    """ORB's FAST corners with at most ``target / cells`` of the strongest per grid cell."""

    def __init__(self, params: FeatureParams | None = None) -> None:
        self.p = params or FeatureParams()
        self._fast = cv2.FastFeatureDetector_create(self.p.fast_threshold, True)

    def detect(
        self, gray: np.ndarray, mask: np.ndarray | None, limit: int,
        box: tuple[int, int, int, int] | None = None,
    ) -> np.ndarray:  # fmt: skip
        """(N, 2) float32 positions of <= ``limit`` bucketed ORB corners where ``mask`` != 0.

        box: (x0, y0, x1, y1), end exclusive: corners are looked for only inside it (``mask``
        then covers the box), at a cost in proportion to its area; positions, the image-border
        margin and the bucket grid stay those of the whole (H, W) image. The strongest FAST
        corners are kept, at most ``limit / cells`` per grid cell."""
        none = np.zeros((0, 2), np.float32)
        if limit <= 0:
            return none
        x0, y0 = (0, 0) if box is None else box[:2]
        crop = gray if box is None else gray[box[1] : box[3], box[0] : box[2]]
        keypoints = self._fast.detect(crop, mask)
        if not keypoints:
            return none
        h, w = gray.shape
        cols, rows = self.p.grid
        xy = np.array([k.pt for k in keypoints], np.float32) + np.float32([x0, y0])
        margin = LK_WINDOW[0] // 2 + 1  # LK needs its window inside the (half) image
        inner = (xy[:, 0] >= margin) & (xy[:, 0] < w - margin)
        inner &= (xy[:, 1] >= margin) & (xy[:, 1] < h - margin)
        if not inner.any():
            return none
        xy = xy[inner]
        response = np.array([k.response for k in keypoints], np.float32)[inner]
        cell = (np.minimum(xy[:, 1] * rows / h, rows - 1).astype(int) * cols) + np.minimum(
            xy[:, 0] * cols / w, cols - 1
        ).astype(int)
        per_cell = max(1, -(-limit // (cols * rows)))
        order = np.lexsort((-response, cell))  # by cell, strongest first
        sorted_cells = cell[order]
        starts = np.searchsorted(sorted_cells, sorted_cells, side="left")
        rank = np.arange(len(order)) - starts
        chosen = order[rank < per_cell]
        chosen = chosen[np.argsort(-response[chosen])][:limit]
        return xy[chosen]


def lk_image(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What LK tracks on: (H, W) uint8 ``gray`` and its (H / 2, W / 2) ``cv2.pyrDown``."""
    return gray, cv2.pyrDown(gray)


def track_lk(
    prev: tuple[np.ndarray, np.ndarray],
    cur: tuple[np.ndarray, np.ndarray],
    xy: np.ndarray,
    guess: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) float32 positions in ``cur`` of (N, 2) points of ``prev`` and (N,) bool success.

    ``prev`` and ``cur`` are ``lk_image`` pairs; positions are full-resolution pixels. The
    pyramidal search runs at half resolution (LK_SCALE: a quarter of the cost) and each point
    is then refined at full resolution from there (one level, small window), which keeps
    long tracks from drifting. Forward, then backward; a point succeeds when it comes back
    within ``LK_FORWARD_BACKWARD_PX`` and lands inside the image.

    guess: (N, 2) predicted positions in ``cur`` (NaN rows: none). Where there is one, the
    search starts there and the backward search at the point, so a motion beyond the pyramid's
    reach is followed and checked.
    """
    if len(xy) == 0:
        return xy.copy(), np.zeros(0, bool)
    xy = xy.reshape(-1, 2).astype(np.float32)
    given = None if guess is None else np.isfinite(guess).all(1)
    if given is None or not given.any():
        p1, ok_forward = _lk_two_scale(prev, cur, xy)
        p0r, ok_back = _lk_two_scale(cur, prev, p1)
    else:
        start = np.where(given[:, None], guess, xy).astype(np.float32)
        p1, ok_forward = _lk_two_scale(prev, cur, xy, start)
        p0r, ok_back = _lk_two_scale(cur, prev, p1, np.where(given[:, None], xy, p1))
    h, w = cur[0].shape
    ok = ok_forward & ok_back
    ok &= np.linalg.norm(p0r - xy, axis=1) < LK_FORWARD_BACKWARD_PX
    ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
    return p1, ok


def _lk_two_scale(
    a: tuple[np.ndarray, np.ndarray],
    b: tuple[np.ndarray, np.ndarray],
    xy: np.ndarray,
    guess: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) float32 positions in ``b`` of (N, 2) float32 points of ``a``, and (N,) success:
    pyramidal LK at half resolution, then one full-resolution level from that guess."""
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, LK_ITERATIONS, 0.01)
    start = None if guess is None else (guess * LK_SCALE).reshape(-1, 1, 2).astype(np.float32)
    coarse, st, _ = cv2.calcOpticalFlowPyrLK(
        a[1], b[1], (xy * LK_SCALE).reshape(-1, 1, 2), start, winSize=LK_WINDOW,
        maxLevel=LK_LEVELS, criteria=criteria,
        flags=0 if guess is None else cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    guess = (coarse / LK_SCALE).astype(np.float32)
    fine, st_fine, _ = cv2.calcOpticalFlowPyrLK(
        a[0], b[0], xy.reshape(-1, 1, 2), guess, winSize=LK_FINE_WINDOW, maxLevel=0,
        criteria=criteria, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    return fine.reshape(-1, 2), (st.ravel() == 1) & (st_fine.ravel() == 1)
