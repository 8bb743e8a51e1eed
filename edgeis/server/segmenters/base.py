"""The segmenter interface the server's batcher calls, in a worker thread, once per batch."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from edgeis.protocol import Prior

Box = tuple[float, float, float, float]


@dataclass(frozen=True, kw_only=True)
class SegmentationTask:
    """One decoded frame to segment, with the device's priors.

    image: (H, W, 3) uint8 BGR. priors: objects the device transferred (class, box, contour).
    new_content_boxes: (x0, y0, x1, y1) pixel boxes of content the device has not seen labelled.
    source_ref / frame_id: name the dataset frame (used by the ground-truth oracle only).
    result_size: (H, W) the detections' masks are drawn at, when ``image`` is the device's
    frame scaled down to the model's input size (the masks at the captured size, as the model
    would give them on that frame); None: at the image's size.
    """

    image: np.ndarray
    frame_id: int
    source_ref: str = ""
    priors: tuple[Prior, ...] = ()
    new_content_boxes: tuple[Box, ...] = ()
    result_size: tuple[int, int] | None = None

    @property
    def mask_shape(self) -> tuple[int, int]:
        """(H, W) of the masks this task's detections carry."""
        return self.result_size if self.result_size is not None else self.image.shape[:2]


@dataclass(frozen=True, kw_only=True)
class Detection:
    """One segmented instance: class id (into class_names), score in [0, 1], (H, W) bool mask."""

    class_id: int
    score: float
    mask: np.ndarray


class SegmenterError(Exception):
    """A segmenter could not process a task for a reason the requester caused (bad reference...)."""


class Segmenter(Protocol):
    """Segments batches of frames. ``segment`` is called from one worker thread at a time.

    A segmenter that needs per-source set-up (the oracle opens the dataset a request names) may
    also define ``prepare(source_ref: str) -> None``: the server calls it in another thread
    before queueing a request, so slow set-up never stalls the model worker for other clients.
    It raises SegmenterError for a reference it cannot serve.
    """

    name: str
    class_names: tuple[str, ...]
    input_sides: tuple[int, int]
    """(min, max) of the input resize (``HelloReply.input_min_side``), pixels; (0, 0): any size."""

    def segment(self, tasks: Sequence[SegmentationTask]) -> list[list[Detection]]:
        """Detections for each task, in task order, their masks of the task's ``mask_shape``.
        Raises SegmenterError for a task's bad input."""
        ...
