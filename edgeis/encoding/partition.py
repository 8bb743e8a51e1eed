"""Region partition (paper V, Fig. 8c): a frame cut into square tiles, each classed by content.

A tile is ``tile_size`` pixels square; tile ``(r, c)`` covers rows ``r*tile_size ..`` and columns
``c*tile_size ..`` (tiles of the last row and column may be cut by the frame's edge). The grid
is ``(ceil(H / tile_size), ceil(W / tile_size))`` ``uint8`` of ``TileClass`` values, the form
``RegionLayout`` carries. A tile an object touches takes that object's class, ``DYNAMIC_OBJECT``
over ``STATIC_OBJECT`` where both touch it (objects' masks are dilated by ``margin_px`` first,
so a mask transferred a few pixels off still lands in its tiles); of the other tiles, those
with new content (and their neighbours) are ``NEW_CONTENT``, the rest ``BACKGROUND``. New
content does not take an object's tile: unexplained features there are most often the
object's own, not yet labelled.

Tile sizes must be a multiple of the encoder's block (``ENCODER_BLOCK_PX``) so no coded block
straddles two tiles of differing quality.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.protocol import Box, TileClass

ENCODER_BLOCK_PX: dict[str, int] = {"jpeg": 16, "webp": 16, "hevc": 32}
"""Coding block side, pixels: a JPEG 4:2:0 MCU is 16; WebP macroblocks are 16; libx265's
``ultrafast`` CTU is 32 (its region-of-interest offsets apply per 16-pixel block)."""

DEFAULT_TILE_PX = 32
"""A multiple of every block in ENCODER_BLOCK_PX: 20 x 15 tiles for a 640 x 480 frame."""


@dataclass(frozen=True, kw_only=True)
class RegionObject:
    """One object the device knows on this frame: (H, W) bool mask; dynamic: it moves in the
    world (or the device cannot tell that it does not), so it gets high quality."""

    mask: np.ndarray
    dynamic: bool = True


def grid_shape(height: int, width: int, tile_size: int) -> tuple[int, int]:
    """(rows, cols) of the tile grid of a height x width frame, pixels."""
    if tile_size < 1:
        raise ValueError(f"tile_size must be >= 1, got {tile_size}")
    return -(-height // tile_size), -(-width // tile_size)


def check_tile_size(tile_size: int, codec_family: str) -> None:
    """ValueError unless ``tile_size`` is a multiple of ``codec_family``'s coding block."""
    block = ENCODER_BLOCK_PX[codec_family]
    if tile_size % block:
        raise ValueError(
            f"tile_size {tile_size} px is not a multiple of the {codec_family} block ({block} px)"
        )


def tiles_touched(mask: np.ndarray, tile_size: int) -> np.ndarray:
    """(rows, cols) bool: tiles holding at least one set pixel of the (H, W) ``mask``."""
    height, width = mask.shape
    rows, cols = grid_shape(height, width, tile_size)
    padded = np.zeros((rows * tile_size, cols * tile_size), bool)
    padded[:height, :width] = mask
    return padded.reshape(rows, tile_size, cols, tile_size).any(axis=(1, 3))


def points_per_tile(points_xy: np.ndarray, shape: tuple[int, int], tile_size: int) -> np.ndarray:
    """(rows, cols) int: how many of the (N, 2) pixel points (x, y) fall in each tile; points
    outside the frame are ignored."""
    height, width = shape
    rows, cols = grid_shape(height, width, tile_size)
    counts = np.zeros((rows, cols), np.int64)
    if len(points_xy) == 0:
        return counts
    xy = np.asarray(points_xy, np.float64).reshape(-1, 2)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
    c = (xy[inside, 0] // tile_size).astype(np.int64)
    r = (xy[inside, 1] // tile_size).astype(np.int64)
    np.add.at(counts, (r, c), 1)
    return counts


def partition_tiles(
    shape: tuple[int, int],
    objects: Sequence[RegionObject],
    *,
    tile_size: int = DEFAULT_TILE_PX,
    margin_px: int = 8,
    new_content_xy: np.ndarray | None = None,
    min_new_points: int = 2,
) -> np.ndarray:
    """Class every tile of an (H, W) frame; returns the (rows, cols) uint8 TileClass grid.

    objects: masks (H, W) bool of the known objects, dilated by ``margin_px`` pixels.
    new_content_xy: (N, 2) pixels of features the device could not explain (points on content
        no edge result has labelled); a tile with at least ``min_new_points`` of them, and its
        8 neighbours, are new content, unless the tile is an object's.
    """
    height, width = shape
    tiles = np.full(grid_shape(height, width, tile_size), TileClass.BACKGROUND, np.uint8)
    kernel = None
    if margin_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin_px + 1,) * 2)
    for wanted in (False, True):  # static objects first, so dynamic ones win shared tiles
        for obj in objects:
            if obj.dynamic != wanted:
                continue
            if obj.mask.shape != (height, width):
                raise ValueError(f"object mask is {obj.mask.shape}, the frame is {shape}")
            mask = _dilated(obj.mask.astype(np.uint8), kernel, margin_px)
            value = TileClass.DYNAMIC_OBJECT if wanted else TileClass.STATIC_OBJECT
            tiles[tiles_touched(mask.astype(bool), tile_size)] = value
    if new_content_xy is not None and len(new_content_xy):
        seeds = points_per_tile(new_content_xy, shape, tile_size) >= min_new_points
        grown = cv2.dilate(seeds.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        tiles[grown & (tiles == TileClass.BACKGROUND)] = TileClass.NEW_CONTENT
    return tiles


def _dilated(mask: np.ndarray, kernel: np.ndarray | None, margin_px: int) -> np.ndarray:
    """``mask`` (H, W) uint8 dilated by ``kernel``, computed only around the mask's bounding box
    (a full-frame dilation per object dominated the device's offload cost)."""
    if kernel is None:
        return mask
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0:
        return mask
    height, width = mask.shape
    x0, y0 = max(0, x - margin_px), max(0, y - margin_px)
    x1, y1 = min(width, x + w + margin_px), min(height, y + h + margin_px)
    grown = np.zeros_like(mask)
    grown[y0:y1, x0:x1] = cv2.dilate(mask[y0:y1, x0:x1], kernel)
    return grown


def tile_pixels(tiles: np.ndarray, tile_size: int, shape: tuple[int, int]) -> np.ndarray:
    """The (rows, cols) grid expanded to an (H, W) array of per-pixel tile values."""
    height, width = shape
    full = np.repeat(np.repeat(tiles, tile_size, axis=0), tile_size, axis=1)
    return full[:height, :width]


def tile_rectangles(
    selected: np.ndarray, tile_size: int, shape: tuple[int, int]
) -> list[tuple[int, int, int, int]]:
    """The (rows, cols) bool ``selected`` tiles as few (x, y, w, h) pixel rectangles, clipped to
    the (H, W) frame: runs along each row, merged downwards while they repeat."""
    height, width = shape
    open_runs: dict[tuple[int, int], list[int]] = {}  # (c0, c1) -> [r0, r1)
    rectangles: list[tuple[int, int, int, int]] = []

    def close(c0: int, c1: int, r0: int, r1: int) -> None:
        x, y = c0 * tile_size, r0 * tile_size
        rectangles.append((x, y, min(c1 * tile_size, width) - x, min(r1 * tile_size, height) - y))

    for r, row in enumerate(selected):
        runs = set()
        edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        for c0, c1 in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
            runs.add((int(c0), int(c1)))
        for run in list(open_runs):
            if run not in runs:
                close(*run, *open_runs.pop(run))
        for run in runs:
            span = open_runs.setdefault(run, [r, r])
            span[1] = r + 1
    for run, (r0, r1) in open_runs.items():
        close(*run, r0, r1)
    return sorted(rectangles, key=lambda rect: (rect[1], rect[0]))


def new_content_boxes(tiles: np.ndarray, tile_size: int, shape: tuple[int, int]) -> list[Box]:
    """(x0, y0, x1, y1) pixel boxes, clipped to the (H, W) frame, of the 8-connected groups of
    NEW_CONTENT tiles (what ``InferRequest.new_content_boxes`` carries)."""
    height, width = shape
    selected = (tiles == TileClass.NEW_CONTENT).astype(np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(selected, connectivity=8)
    boxes: list[Box] = []
    for label in range(1, count):
        c0, r0, cw, rh = (int(v) for v in stats[label, :4])
        boxes.append(
            (
                float(c0 * tile_size),
                float(r0 * tile_size),
                float(min((c0 + cw) * tile_size, width)),
                float(min((r0 + rh) * tile_size, height)),
            )
        )
    return boxes


def class_shares(tiles: np.ndarray) -> dict[str, float]:
    """Share of tiles in each TileClass, by lower-case class name."""
    total = max(1, tiles.size)
    return {c.name.lower(): float((tiles == c).sum()) / total for c in TileClass}
