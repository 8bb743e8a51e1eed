"""Mask prediction (III-C): an object's contour carried to a new view through 3D.

The contour of the source mask (``cv2.findContours``) is lifted to 3D: each contour pixel takes
its depth from its k = 12 nearest in-mask features (which have 3D points), by a plane fitted to
their inverse depths (``contour_depths``); it is back-projected
with the source pose, moved by the object's motion (identity for a static object), projected into
the current view and filled. Holes are contours of their own and are cut out again.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.client.vo.pinhole import PinholeCamera, invert, transform

NEAREST_FEATURES = 12
# The slope penalty of the local inverse-depth plane, per px^2 of the neighbours' mean squared
# distance to the contour pixel: larger pulls the fit towards the neighbours' mean.
DEPTH_SLOPE_RIDGE = 0.3
MIN_PLANE_FEATURES = 4  # fewer neighbours with depth: their mean depth
# How far beyond the neighbours' inverse depths the plane may reach at the contour, a share of
# their range.
DEPTH_EXTRAPOLATION = 0.5
CONTOUR_STEP = 2  # use every 2nd contour pixel ...
MAX_CONTOUR_POINTS = 800  # ... or fewer: a long contour is sampled at most this many times
MAX_DEPTH_FEATURES = 128  # contour depths come from at most this many features
MIN_DEPTH = 1e-3


@dataclass(frozen=True)
class ProjectedMask:
    """mask: (H, W) bool in the current view; depth: mean depth of its contour there (for
    occlusion order); visible: share of contour points in front of the camera."""

    mask: np.ndarray
    depth: float
    visible: float


def k_nearest(points: np.ndarray, k: int, queries: np.ndarray | None = None) -> np.ndarray:
    """(Q, k) indices into (P, 2) ``points`` of the k nearest to each of (Q, 2) ``queries``
    (pixels; a row's order is arbitrary), 1 <= k <= P. Without ``queries``: the k nearest other
    points of each point (Q = P, k < P)."""
    p = points.astype(np.float64)
    q = p if queries is None else queries.astype(np.float64)
    # |q - p|^2 = |q|^2 + |p|^2 - 2 q.p: one matrix product instead of a (Q, P, 2) array.
    d2 = (q * q).sum(1)[:, None] + (p * p).sum(1)[None, :] - 2.0 * (q @ p.T)
    if queries is None:
        np.fill_diagonal(d2, np.inf)
    return np.argpartition(d2, k - 1, axis=1)[:, :k]


def contour_depths(
    contour_xy: np.ndarray, feature_xy: np.ndarray, feature_depth: np.ndarray
) -> np.ndarray:
    """(C,) depth of each of (C, 2) contour pixels from the k nearest of (F, 2) features with
    (F,) depths.

    The contour lies outside the features (they are found some pixels inside the mask), and on
    a near, slanted face the depth changes across it, so the neighbours' mean puts the contour
    at the depth of the face's middle and its projection lags behind the true edge. The
    neighbours' inverse depths are therefore fitted by a plane in the image (a planar face's
    inverse depth is affine in its pixels), its slope held towards zero by a ridge
    (``DEPTH_SLOPE_RIDGE``: collinear or noisy neighbours fall back to their mean), evaluated at
    the contour pixel and kept within ``DEPTH_EXTRAPOLATION`` of the neighbours' range beyond
    them (and at most twice the farthest one's depth). With fewer than ``MIN_PLANE_FEATURES``
    features, the mean depth of all of them."""
    k = min(NEAREST_FEATURES, len(feature_xy))
    nearest = k_nearest(feature_xy, k, contour_xy)
    if k < MIN_PLANE_FEATURES:
        return feature_depth[nearest].mean(1)
    offsets = feature_xy[nearest].astype(np.float64) - contour_xy[:, None, :]  # (C, k, 2)
    inverse = 1.0 / np.maximum(feature_depth[nearest], MIN_DEPTH)  # (C, k)
    design = np.concatenate([offsets, np.ones((*offsets.shape[:2], 1))], axis=2)  # (C, k, 3)
    normal = np.einsum("cki,ckj->cij", design, design)
    ridge = DEPTH_SLOPE_RIDGE * (offsets**2).sum(2).mean(1)
    normal[:, 0, 0] += ridge
    normal[:, 1, 1] += ridge
    rhs = np.einsum("cki,ck->ci", design, inverse)
    at_contour = np.linalg.solve(normal, rhs[..., None])[:, 2, 0]  # the plane at offset 0
    low, high = inverse.min(1), inverse.max(1)
    margin = DEPTH_EXTRAPOLATION * (high - low)
    # At most twice the farthest neighbour's depth: the plane must not reach past infinity.
    return 1.0 / np.clip(at_contour, np.maximum(low - margin, 0.5 * low), high + margin)


def _contour_canvas(mask: np.ndarray, border_px: int) -> tuple[np.ndarray | None, np.ndarray]:
    """The (h, w) uint8 crop of ``mask`` around its pixels whose contours are traced, and the
    (2,) offset to subtract from crop pixels to get image pixels. Sides of the crop on the
    image border are extended by ``border_px`` (border replicated), the others by one
    background pixel. None for an empty mask."""
    x, y, bw, bh = cv2.boundingRect(mask.astype(np.uint8))  # of the non-zero pixels
    if bw == 0:
        return None, np.zeros(2)
    h, w = mask.shape
    crop = mask[y : y + bh, x : x + bw].astype(np.uint8)
    sides = [y == 0, y + bh == h, x == 0, x + bw == w]  # top, bottom, left, right
    pads = [border_px if side and border_px > 0 else 0 for side in sides]
    if any(pads):
        crop = cv2.copyMakeBorder(crop, *pads, cv2.BORDER_REPLICATE)
    crop = cv2.copyMakeBorder(crop, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    return crop, np.array([pads[2] + 1 - x, pads[0] + 1 - y], np.float64)


@dataclass(frozen=True)
class SourceContours:
    """The sampled contours of a source mask, traced once and projected on every frame.

    points: per contour, (C, 2) float64 image pixels (outside the image where the mask was
    extended beyond its border); holes: whether each contour bounds a hole; shape: (H, W).
    """

    points: tuple[np.ndarray, ...]
    holes: tuple[bool, ...]
    shape: tuple[int, int]


def source_contours(mask: np.ndarray, border_px: int = 0) -> SourceContours | None:
    """The contours of (H, W) bool ``mask`` (None when it is empty). border_px: where the mask
    touches the image border, the object is taken to go on beyond it: the mask is extended
    outward by this many pixels (border rows and columns replicated) before tracing, so the
    part that comes into view is predicted too."""
    u8, offset = _contour_canvas(mask, border_px)
    if u8 is None:
        return None
    contours, hierarchy = cv2.findContours(u8, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    points, holes = [], []
    for number, contour in enumerate(contours):
        step = max(CONTOUR_STEP, -(-len(contour) // MAX_CONTOUR_POINTS))
        pts = contour[::step, 0, :] if len(contour[::step]) >= 3 else contour[:, 0, :]
        points.append(pts.astype(np.float64) - offset)
        holes.append(bool(hierarchy[0][number][3] >= 0))
    return SourceContours(points=tuple(points), holes=tuple(holes), shape=mask.shape)


def project_contours(
    contours: SourceContours, to_target: np.ndarray, feature_xy: np.ndarray,
    feature_depth: np.ndarray, camera: PinholeCamera,
) -> ProjectedMask | None:  # fmt: skip
    """The mask in a target view of an object whose source contours are ``contours``.

    to_target: (4, 4) source camera -> target camera (for a moving object, with its motion);
    feature_xy, feature_depth: (F, 2) pixels and (F,) depths (source camera) of in-mask
    features, F >= 1 (at most MAX_DEPTH_FEATURES are used, evenly picked). None when nothing
    of the object lands in front of the target camera.
    """
    h, w = contours.shape
    if len(feature_xy) > MAX_DEPTH_FEATURES:
        pick = np.linspace(0, len(feature_xy) - 1, MAX_DEPTH_FEATURES).astype(int)
        feature_xy, feature_depth = feature_xy[pick], feature_depth[pick]
    every = np.concatenate(contours.points)
    z_all = contour_depths(every, feature_xy, feature_depth)
    pc_all = transform(to_target, camera.backproject(every, z_all))
    out = np.zeros((h, w), np.uint8)
    depths, front, start = [], 0, 0
    for pts, is_hole in zip(contours.points, contours.holes, strict=True):
        pc = pc_all[start : start + len(pts)]
        start += len(pts)
        ok = pc[:, 2] > MIN_DEPTH
        front += int(ok.sum())
        if ok.sum() < 3:
            continue
        uv, zt = camera.project(pc[ok])
        depths.append(zt)
        poly = np.round(np.clip(uv, -4 * w, 5 * w)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(out, [poly], 0 if is_hole else 1)
    if not depths:
        return None
    return ProjectedMask(
        mask=out.view(bool), depth=float(np.median(np.concatenate(depths))),
        visible=front / len(every),
    )  # fmt: skip


def project_mask(
    source_mask: np.ndarray, T_cw_source: np.ndarray, T_cw_target: np.ndarray,
    feature_xy: np.ndarray, feature_depth: np.ndarray, camera: PinholeCamera,
    motion_w: np.ndarray | None = None, border_px: int = 0,
) -> ProjectedMask | None:  # fmt: skip
    """``source_mask`` (H, W) bool seen from T_cw_source, predicted in T_cw_target.

    feature_xy, feature_depth: (F, 2) pixels and (F,) depths (source camera) of in-mask features,
    F >= 1; motion_w: (4, 4) world-frame motion of the object between the two views (None:
    static); border_px: as ``source_contours``. None when nothing of the object lands in front
    of the target camera.
    """
    contours = source_contours(source_mask, border_px)
    if contours is None:
        return None
    to_target = (
        T_cw_target @ (motion_w if motion_w is not None else np.eye(4)) @ invert(T_cw_source)
    )
    return project_contours(contours, to_target, feature_xy, feature_depth, camera)
