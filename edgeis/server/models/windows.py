"""Prior regions -> rectangular windows of cells on one feature map (IV-A's "downsampled boxes").

A window is ``(y0, y1, x0, x1)``: rows y0..y1-1 and columns x0..x1-1 of a map. The windows of a
map's regions are returned as disjoint rectangles that exactly tile the union of the regions'
windows, so no cell is computed twice and no cell outside every region is computed at all
(merging overlapping windows into their bounding rectangle would, for several objects, cover most
of the map).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

Window = tuple[int, int, int, int]


def box_rectangles(
    boxes: torch.Tensor, stride: tuple[int, int], shape: tuple[int, int], pad_cells: int
) -> list[Window]:
    """The window of cells of each of ``boxes`` (they may overlap; ``disjoint_windows`` tiles
    their union): the cells whose anchor centres (``cell * stride``, px) fall in the box.

    boxes: (R, 4) x0 y0 x1 y1 in pixels of the resized image (already padded in pixels).
    stride: (sy, sx) px per cell. shape: (H, W) cells of the map. pad_cells: extra cells each side.
    """
    sy, sx = stride
    h, w = shape
    rectangles = []
    for x0, y0, x1, y1 in boxes.tolist():
        wy0 = max(0, math.floor(y0 / sy) - pad_cells)
        wx0 = max(0, math.floor(x0 / sx) - pad_cells)
        wy1 = min(h, math.ceil(y1 / sy) + 1 + pad_cells)
        wx1 = min(w, math.ceil(x1 / sx) + 1 + pad_cells)
        if wy1 > wy0 and wx1 > wx0:
            rectangles.append((wy0, wy1, wx0, wx1))
    return rectangles


def union_area(rectangles: list[Window], shape: tuple[int, int]) -> int:
    """Cells of an (H, W) map in the union of (possibly overlapping) ``rectangles``: the
    ``window_area`` of their ``disjoint_windows``, counted on a raster, which is cheaper than the
    sweep when only the count decides (a fallback to the whole map)."""
    covered = np.zeros(shape, dtype=bool)
    for y0, y1, x0, x1 in rectangles:
        covered[y0:y1, x0:x1] = True
    return int(covered.sum())


def _merge_intervals(intervals: list[tuple[int, int]]) -> list[tuple[int, int]]:
    merged: list[tuple[int, int]] = []
    for start, end in sorted(intervals):
        if merged and start <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], end))
        else:
            merged.append((start, end))
    return merged


def disjoint_windows(windows: list[Window]) -> list[Window]:
    """Disjoint rectangles whose union is the union of ``windows`` (a sweep over rows: within each
    band of rows between window edges the covered columns are merged into runs; a run that
    continues the same run of the band above extends that rectangle)."""
    if not windows:
        return []
    edges = sorted({y for y0, y1, _, _ in windows for y in (y0, y1)})
    done: list[Window] = []
    open_runs: dict[tuple[int, int], int] = {}  # (x0, x1) -> y0 of the rectangle being grown
    for top, bottom in itertools.pairwise(edges):
        runs = _merge_intervals(
            [(x0, x1) for y0, y1, x0, x1 in windows if y0 <= top and y1 >= bottom]
        )
        still_open = {}
        for run in runs:
            still_open[run] = open_runs.pop(run, top)
        for (x0, x1), y0 in open_runs.items():
            done.append((y0, top, x0, x1))
        open_runs = still_open
    for (x0, x1), y0 in open_runs.items():
        done.append((y0, edges[-1], x0, x1))
    return sorted(done)


def window_area(windows: list[Window]) -> int:
    """Number of cells in non-overlapping ``windows``."""
    return sum((y1 - y0) * (x1 - x0) for y0, y1, x0, x1 in windows)
