"""A base for 2D trackers that step masks frame to frame and replay late edge results.

The device shows masks on every frame (``predict``) and gets the edge's masks for an *older*
frame some hundred milliseconds later (``update``). A frame-to-frame tracker therefore keeps the
recent grey images keyed by frame index: a late result is attached to its own frame and stepped
forward through the stored frames to the newest one, so it arrives at the current frame already
carried over the delay.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from edgeis.client.flow_warp import to_gray
from edgeis.client.interfaces import TrackedMask, TrackerSignals, TransferMethod

HISTORY_FRAMES = 90  # frame indices: 3 s at 30 fps, longer than any useful edge round trip


@dataclass
class ObjectState:
    """One object carried by a 2D tracker.

    source: the edge mask it started from; mask: (H, W) float32 soft mask on the current frame
    (0..1, thresholded at 0.5 for display); extra: tracker-specific state (a box, a KCF model).
    """

    source: TrackedMask
    mask: np.ndarray
    extra: object = None


class ReplayTracker:
    """Frame-to-frame mask tracker skeleton; subclasses define how one object steps.

    Subclasses implement ``_start`` (an object's state on the frame of its edge mask) and
    ``_step`` (the state on the next frame, from the previous and the current grey image).
    """

    name = "replay"
    method: TransferMethod  # what a subclass names its masks

    def __init__(self, history: int = HISTORY_FRAMES) -> None:
        self._grays: dict[int, np.ndarray] = {}
        self._history = history
        self._objects: list[ObjectState] = []
        self._frame = -1  # newest frame the objects are carried to
        self._source = -1  # frame of the edge result being carried

    # -- MaskTracker ---------------------------------------------------------------------------

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        if frame_index < self._source:
            return  # older than the result already carried
        gray = self._grays.get(frame_index)
        if gray is None:
            gray = to_gray(image)
            self._remember(frame_index, gray)
        self._source = frame_index
        self._objects = [
            self._start(gray, m, m.mask.astype(np.float32)) for m in masks if m.mask.any()
        ]
        self._frame = frame_index
        later = sorted(i for i in self._grays if i > frame_index)
        for index in later:
            self._advance(index)

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        if frame_index not in self._grays:
            self._remember(frame_index, to_gray(image))
        if frame_index > self._frame and self._objects:
            self._advance(frame_index)
        return [
            replace(o.source, mask=o.mask >= 0.5, method=self.method)
            for o in self._objects
            if (o.mask >= 0.5).any()
        ]

    def signals(self) -> TrackerSignals | None:
        """None: a frame-to-frame tracker sees no features."""
        return None

    # -- internals -----------------------------------------------------------------------------

    def _remember(self, frame_index: int, gray: np.ndarray) -> None:
        self._grays[frame_index] = gray
        oldest = max(self._grays) - self._history
        for index in [i for i in self._grays if i <= oldest]:
            del self._grays[index]

    def _advance(self, frame_index: int) -> None:
        """Step every object from ``self._frame`` to ``frame_index``."""
        prev = self._grays.get(self._frame)
        cur = self._grays[frame_index]
        if prev is None or prev.shape != cur.shape:
            self._frame = frame_index
            return  # no image to step from (or the size changed): hold
        self._prepare(prev, cur)
        self._objects = [self._step(o, prev, cur) for o in self._objects]
        self._frame = frame_index

    def _prepare(self, prev: np.ndarray, cur: np.ndarray) -> None:
        """Hook: per-frame-pair work shared by all objects (e.g. dense flow)."""

    def _start(self, gray: np.ndarray, source: TrackedMask, mask: np.ndarray) -> ObjectState:
        return ObjectState(source=source, mask=mask)

    def _step(self, obj: ObjectState, prev: np.ndarray, cur: np.ndarray) -> ObjectState:
        raise NotImplementedError


def shift_scale_mask(
    mask: np.ndarray, centre_from: tuple[float, float], centre_to: tuple[float, float], scale: float
) -> np.ndarray:
    """(H, W) float32 ``mask`` scaled by ``scale`` about ``centre_from`` and moved to ``centre_to``.

    Centres are (x, y) pixels. Pixels leaving the image are lost; new ones are 0.
    """
    (x0, y0), (x1, y1) = centre_from, centre_to
    affine = np.array([[scale, 0.0, x1 - scale * x0], [0.0, scale, y1 - scale * y0]], np.float64)
    h, w = mask.shape
    return cv2.warpAffine(mask, affine, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
