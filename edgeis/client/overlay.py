"""Overlay output: masks drawn on frames, written as an MP4 video or a folder of PNGs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from edgeis.client.tracker import TrackedMask

_PALETTE = np.array(
    [
        (230, 25, 75),
        (60, 180, 75),
        (255, 225, 25),
        (0, 130, 200),
        (245, 130, 48),
        (145, 30, 180),
        (70, 240, 240),
        (240, 50, 230),
        (210, 245, 60),
        (250, 190, 190),
    ],
    dtype=np.uint8,
)


def draw_overlay(
    image: np.ndarray, masks: Sequence[TrackedMask], class_names: Sequence[str]
) -> np.ndarray:
    """A copy of ``image`` ((H, W, 3) uint8 BGR) with masks tinted and outlined, labels drawn."""
    out = image.copy()
    for tracked in masks:
        color = _PALETTE[tracked.instance_id % len(_PALETTE)]
        region = tracked.mask
        out[region] = (0.5 * out[region] + 0.5 * color).astype(np.uint8)
        contours, _ = cv2.findContours(
            region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in color), 2)
        ys, xs = np.nonzero(region)
        if len(xs):
            name = class_names[tracked.class_id] if tracked.class_id < len(class_names) else "?"
            label = f"{name} {tracked.method}"
            cv2.putText(
                out,
                label,
                (int(xs.min()), max(12, int(ys.min()) - 4)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
    return out


class OverlayWriter:
    """Writes overlay frames to an MP4 file and/or numbered PNGs in a folder."""

    def __init__(self, *, video_path: Path | None, png_dir: Path | None, fps: float) -> None:
        self._video_path = video_path
        self._png_dir = png_dir
        self._fps = fps
        self._video: cv2.VideoWriter | None = None
        if png_dir is not None:
            png_dir.mkdir(parents=True, exist_ok=True)

    @property
    def active(self) -> bool:
        """Whether any output was asked for (drawing can be skipped otherwise)."""
        return self._video_path is not None or self._png_dir is not None

    def write(self, index: int, frame: np.ndarray) -> None:
        """Append ``frame`` ((H, W, 3) uint8 BGR), the overlay of camera frame ``index``."""
        if self._video_path is not None:
            if self._video is None:
                self._video_path.parent.mkdir(parents=True, exist_ok=True)
                height, width = frame.shape[:2]
                fourcc = cv2.VideoWriter_fourcc(*"mp4v")
                self._video = cv2.VideoWriter(
                    str(self._video_path), fourcc, self._fps, (width, height)
                )
                if not self._video.isOpened():
                    raise OSError(f"cannot open {self._video_path} for MP4 writing")
            self._video.write(frame)
        if self._png_dir is not None:
            path = self._png_dir / f"{index:06d}.png"
            if not cv2.imwrite(str(path), frame):
                raise OSError(f"cannot write {path}")

    def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None
