"""Conversions between binary masks and contour rings, the form masks travel in.

A ring is an ``(N, 2) int32`` array of ``(x, y)`` pixel coordinates, N >= 3, tracing boundary
pixels (as ``cv2.findContours`` does). Its orientation says what it is: a ring with negative signed
area in image coordinates (``cv2.contourArea(ring, oriented=True) <= 0``, OpenCV's outer borders)
bounds foreground, pixels on the ring included; a ring with positive signed area (OpenCV's hole
borders) traces the foreground pixels around a hole, and the pixels strictly inside it are
background. Rings are painted largest first, so an island inside a hole survives.
``mask_to_rings`` followed by ``rings_to_mask`` reproduces the mask exactly with ``epsilon_px=0``.
``mask_to_wire`` is the one conversion of a mask into what a reply instance or a request prior
carries: its box and its rings fitted to the protocol's limits.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from edgeis.protocol.limits import MAX_RING_POINTS, MAX_RINGS


def mask_to_rings(
    mask: np.ndarray, *, epsilon_px: float = 0.0, min_area_px: float = 0.0
) -> list[np.ndarray]:
    """Outer contours and holes of a binary mask.

    mask: (H, W) bool or uint8, nonzero = inside.
    epsilon_px: Douglas-Peucker tolerance in pixels (0 keeps every contour vertex).
    min_area_px: rings enclosing less area than this (pixels) are dropped.
    Returns rings as (N, 2) int32 arrays of (x, y), each with N >= 3.
    """
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    binary = (mask != 0).view(np.uint8)  # a new array: the caller's mask is left as it was
    contours, _ = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    rings: list[np.ndarray] = []
    for contour in contours:
        if epsilon_px > 0:
            contour = cv2.approxPolyDP(contour, epsilon_px, closed=True)
        ring = contour.reshape(-1, 2).astype(np.int32)
        if len(ring) < 3:
            ring = _degenerate_to_ring(ring)
        if cv2.contourArea(ring) < min_area_px:
            continue
        rings.append(ring)
    return rings


def _degenerate_to_ring(points: np.ndarray) -> np.ndarray:
    """A one- or two-point contour (a dot or a line of pixels) as a 3-point ring over them."""
    if len(points) == 1:
        return np.repeat(points, 3, axis=0)
    return np.array([points[0], points[1], points[0]], dtype=np.int32)


def is_hole(ring: np.ndarray) -> bool:
    """Whether ``ring`` is a hole border (positive signed area in image coordinates)."""
    return cv2.contourArea(np.asarray(ring, dtype=np.int32), oriented=True) > 0


def rings_to_mask(rings: Sequence[np.ndarray], height: int, width: int) -> np.ndarray:
    """Rasterise rings (see the module docstring) into a (height, width) bool mask."""
    mask = np.zeros((height, width), dtype=np.uint8)
    by_size = sorted(
        rings, key=lambda r: abs(cv2.contourArea(np.asarray(r, np.int32))), reverse=True
    )
    for ring in by_size:
        pts = np.asarray(ring, dtype=np.int32).reshape(-1, 1, 2)
        if is_hole(ring):
            inside = np.zeros_like(mask)
            cv2.fillPoly(inside, [pts], 1)
            cv2.polylines(inside, [pts], isClosed=True, color=0)
            mask[inside == 1] = 0
        else:
            cv2.fillPoly(mask, [pts], 1)
            cv2.polylines(mask, [pts], isClosed=True, color=1)
    return mask.astype(bool)


def resized_mask(mask: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width) bool mask of (H, W) ``mask`` resampled to that size: each pixel inside
    when over half of what it covers is (area-averaged down, bilinear up)."""
    if mask.shape[:2] == (height, width):
        return mask.astype(bool, copy=False)
    shrinking = width * height < mask.shape[0] * mask.shape[1]
    level = cv2.resize(
        (mask != 0).view(np.uint8) * np.uint8(255), (width, height),
        interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR,
    )  # fmt: skip
    return level > 127


def mask_box(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    """Tight box (x0, y0, x1, y1) in pixels, exclusive of x1/y1, or None for an empty mask."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask, dtype=np.uint8))
    if w == 0:
        return None
    return float(x), float(y), float(x + w), float(y + h)


def fit_rings(rings: Sequence[np.ndarray], *, max_rings: int, max_points: int) -> list[np.ndarray]:
    """At most ``max_rings`` rings (the largest by area), each simplified to <= ``max_points``.

    Simplification doubles the Douglas-Peucker tolerance (from 0.5 px) until the ring fits; a
    ring it thins to fewer than 3 points becomes a 3-point ring over them, as in
    ``mask_to_rings``.
    """
    if max_points < 3:
        raise ValueError(f"max_points must be >= 3 (a ring's least), got {max_points}")
    largest = sorted(rings, key=lambda r: abs(cv2.contourArea(r)), reverse=True)[:max_rings]
    fitted = []
    for ring in largest:
        epsilon = 0.5
        while len(ring) > max_points:
            ring = cv2.approxPolyDP(ring.reshape(-1, 1, 2), epsilon, closed=True).reshape(-1, 2)
            epsilon *= 2
        ring = ring.astype(np.int32)
        fitted.append(_degenerate_to_ring(ring) if len(ring) < 3 else ring)
    return fitted


def mask_to_wire(
    mask: np.ndarray, epsilon_px: float
) -> tuple[tuple[float, float, float, float], tuple[np.ndarray, ...]] | None:
    """The box and rings an (H, W) bool mask travels as (a reply ``Instance``, a request
    ``Prior``): ``mask_box``, and ``mask_to_rings`` at ``epsilon_px`` fitted by ``fit_rings`` to
    ``MAX_RINGS`` rings of ``MAX_RING_POINTS`` points; None for an empty mask."""
    box = mask_box(mask)
    if box is None:
        return None
    rings = fit_rings(
        mask_to_rings(mask, epsilon_px=epsilon_px), max_rings=MAX_RINGS, max_points=MAX_RING_POINTS
    )
    if not rings:
        return None
    return box, tuple(rings)
