"""What the VO keeps of one frame: its features, their tracks, its pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class VoFrame:
    """One processed frame.

    index: frame index; xy: (N, 2) float32 feature pixels;
    rows / uids: (N,) int64 map row and unique id of each feature's track; T_cw: (4, 4) world ->
    camera, or None when the frame could not be localised; gray: (H, W) uint8, kept for the 2D
    fallback; small: ``features.lk_image`` of it (what LK tracks on: the image and its half);
    inliers: background points that supported the pose.
    """

    index: int
    xy: np.ndarray
    rows: np.ndarray
    uids: np.ndarray
    gray: np.ndarray
    small: tuple[np.ndarray, np.ndarray]
    T_cw: np.ndarray | None = None
    inliers: int = 0
    epoch: int = 0  # map generation the pose belongs to (a re-initialisation starts a new one)
