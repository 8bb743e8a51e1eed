"""``homography``: an object's mask carried by a homography of its own tracked features.

Where the VO cannot carry an object through 3D (too few in-mask points with depth, the camera not
localised, its points not one rigid body) but its tracks well inside it fit one homography
closely (``HomographyTransfer``: RIGID_INLIER_SHARE within RIGID_PX), it moves as a rigid plane
(a rigid object moving, or a far one). ``fit_homography`` and ``warp_mask`` also serve the sparse
fallback (``sparse``) with looser thresholds.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeis.client.interfaces import TransferMethod
from edgeis.client.transfer.labels import padded_box
from edgeis.client.transfer.strategy import (
    RIGID_INLIER_SHARE,
    RIGID_PX,
    Carried,
    ObjectSupport,
    ObjectView,
)

MIN_HOMOGRAPHY_MATCHES = 8
MIN_HOMOGRAPHY_INLIERS = 6
MIN_FULL_HOMOGRAPHY = 20
# A model >= 60 % of the matches fit is found by 64 samples with odds 0.9998 (0.6 ** 4 per try).
RANSAC_ITERATIONS = 64
MAX_AREA_CHANGE = 1.6
RANSAC_PX = 3.0
# cv2.RANSAC, not the 3-5x faster cv2.USAC_FAST: USAC finds more inliers, so more deforming
# objects pass the rigid test of the mask tracker (DAVIS camel 0.902 -> 0.883, cows 0.895 -> 0.879
# with it, mean 0.804 -> 0.801; a stricter 0.95 inlier share did not win that back).
HOMOGRAPHY_METHOD = cv2.RANSAC
MIN_INLIER_SHARE = 0.6  # below this the features do not move as one rigid plane


def fit_homography(
    src_xy: np.ndarray, dst_xy: np.ndarray, *, share: float = MIN_INLIER_SHARE,
    threshold_px: float = RANSAC_PX,
) -> np.ndarray | None:  # fmt: skip
    """(3, 3) pixel transform taking (N, 2) ``src_xy`` to ``dst_xy`` when ``share`` of them fit
    it within ``threshold_px``; None otherwise (too few, or not one rigid plane).

    A full homography needs MIN_FULL_HOMOGRAPHY matches (with fewer, often bunched on a thin
    object, its perspective terms extrapolate wildly); from MIN_HOMOGRAPHY_MATCHES a similarity
    (shift, rotation, scale) is fitted instead. Transforms that scale the area by more than
    MAX_AREA_CHANGE are refused.
    """
    n = len(src_xy)
    if n < MIN_HOMOGRAPHY_MATCHES:
        return None
    src = src_xy.astype(np.float32).reshape(-1, 2)
    dst = dst_xy.astype(np.float32).reshape(-1, 2)
    if n >= MIN_FULL_HOMOGRAPHY:
        H, inliers = cv2.findHomography(
            src, dst, HOMOGRAPHY_METHOD, threshold_px, maxIters=RANSAC_ITERATIONS
        )
    else:
        A, inliers = cv2.estimateAffinePartial2D(
            src, dst, method=cv2.RANSAC, ransacReprojThreshold=threshold_px,
            maxIters=RANSAC_ITERATIONS,
        )  # fmt: skip
        H = None if A is None else np.vstack([A, [0.0, 0.0, 1.0]])
    count = 0 if inliers is None else int(inliers.sum())
    if H is None or count < max(MIN_HOMOGRAPHY_INLIERS, share * n):
        return None
    area = abs(np.linalg.det(H[:2, :2]))
    if not 1.0 / MAX_AREA_CHANGE <= area <= MAX_AREA_CHANGE or np.abs(H[2, :2]).max() > 2e-3:
        return None
    return H


def warp_mask(mask: np.ndarray, H: np.ndarray) -> np.ndarray:
    """(H, W) bool ``mask`` mapped by the (3, 3) pixel homography ``H``; pixels that come from
    beyond the image border take the border's value (the object goes on past the border)."""
    h, w = mask.shape
    out = np.zeros((h, w), bool)
    box = padded_box(mask, 0)
    if box is None:
        return out
    x0, y0, x1, y1 = box
    if x0 == 0 or y0 == 0 or x1 == w or y1 == h:
        # Cut by the border: what comes from beyond it repeats the border, anywhere in view.
        x0, y0, x1, y1 = 0, 0, w, h
    else:
        # Otherwise the mask lands inside the image of its bounding box (a quadrilateral, as
        # fit_homography refuses strong perspective): only that part is warped.
        corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]], np.float64)
        moved = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), H).reshape(-1, 2)
        x0, y0 = np.clip(np.floor(moved.min(0)).astype(int) - 1, 0, [w, h])
        x1, y1 = np.clip(np.ceil(moved.max(0)).astype(int) + 2, 0, [w, h])
        if x1 <= x0 or y1 <= y0:
            return out
    shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
    out[y0:y1, x0:x1] = cv2.warpPerspective(
        mask.astype(np.uint8), shift @ H, (int(x1 - x0), int(y1 - y0)), flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(bool)  # fmt: skip
    return out


class HomographyTransfer:
    """The rigid-2D strategy: a close homography fit of the object's inner tracks.

    An object no homography fitted keeps failing until the next edge result (its tracks only
    get fewer, and a deformation away from the result only grows), so it is not fitted again
    until ``reset``.
    """

    def __init__(self) -> None:
        self._not_planar: set[int] = set()

    def reset(self) -> None:
        """A new edge result: every object may be fitted again."""
        self._not_planar = set()

    def fit(self, view: ObjectView) -> np.ndarray | None:
        """The (3, 3) pixel homography of the object's tracks, or None."""
        instance_id = view.obj.instance_id
        if instance_id in self._not_planar:
            return None
        H = fit_homography(
            view.fit_src_xy, view.fit_dst_xy, share=RIGID_INLIER_SHARE, threshold_px=RIGID_PX
        )
        if H is None:
            self._not_planar.add(instance_id)
        return H

    def draw(self, view: ObjectView, H: np.ndarray) -> Carried:
        method = TransferMethod.HOMOGRAPHY
        return Carried(
            mask=warp_mask(view.obj.mask, H), method=method,
            support=ObjectSupport(points=len(view.src_i), method=method),
        )  # fmt: skip
