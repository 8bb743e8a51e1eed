"""The device-side mask tracker interface, and the "hold the last mask" placeholder.

A tracker receives the edge's accurate masks for some frames (``update``) and predicts masks for
every frame (``predict``). The motion-aware transfer (visual odometry) and the baselines (EAAR
motion vectors, EdgeDuet KCF, dense flow) implement the same interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from edgeis.camera import CameraIntrinsics


@dataclass(frozen=True, kw_only=True)
class TrackedMask:
    """One object's mask on the current frame.

    instance_id: the device's id for the object (stable across frames); class_id: model class;
    score: the edge's confidence; mask: (H, W) bool; source_frame: index of the frame whose edge
    result this mask derives from; method: what produced it (e.g. "edge", "hold").
    """

    instance_id: int
    class_id: int
    score: float
    mask: np.ndarray
    source_frame: int
    method: str


class MaskTracker(Protocol):
    """Carries edge masks forward to the frames in between edge results."""

    name: str

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        """Accept the edge's masks for frame ``frame_index`` (image: (H, W, 3) uint8 BGR)."""
        ...

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        """Masks for frame ``frame_index``, which is at least as new as every update's frame."""
        ...


class HoldLastMask:
    """Placeholder tracker: shows the last edge masks unchanged ("hold the last mask").

    It ignores all motion, so its accuracy falls as the camera and objects move; it is the
    floor every real tracker must beat.
    """

    name = "hold"

    def __init__(self) -> None:
        self._masks: list[TrackedMask] = []
        self._frame = -1

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        if frame_index < self._frame:
            return  # an older result than the one held: keep the newer
        self._frame = frame_index
        self._masks = list(masks)

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        return [
            TrackedMask(
                instance_id=m.instance_id,
                class_id=m.class_id,
                score=m.score,
                mask=m.mask,
                source_frame=m.source_frame,
                method="hold",
            )
            for m in self._masks
        ]


TRACKERS = ("hold", "flow", "eaar", "edgeduet", "edgeis", "edgeis-2d")


def build_tracker(name: str, *, intrinsics: CameraIntrinsics) -> MaskTracker:
    """The tracker called ``name`` (one of TRACKERS) for a camera with ``intrinsics``."""
    if name == "hold":
        return HoldLastMask()
    if name == "flow":
        from edgeis.client.trackers.flow import FlowTracker

        return FlowTracker()
    if name == "eaar":
        from edgeis.client.trackers.eaar import MotionVectorTracker

        return MotionVectorTracker()
    if name == "edgeduet":
        from edgeis.client.trackers.edgeduet import KcfBoxTracker

        return KcfBoxTracker()
    if name == "edgeis":
        from edgeis.client.vo.mask_tracker import VoMaskTracker

        return VoMaskTracker(intrinsics)
    if name == "edgeis-2d":
        from edgeis.client.vo.mask_tracker import VoMaskTracker

        return VoMaskTracker(intrinsics, transfer_3d=False)
    raise ValueError(f"unknown tracker {name!r}; known: {TRACKERS}")
