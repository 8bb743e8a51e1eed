"""The device's tracker contract: what a mask tracker is given, what it shows, what it reports.

A tracker receives the edge's accurate masks for some frames (``update``), predicts masks for
every frame (``predict``) and reports what it knows about the last predicted frame to the
offload policy (``signals``). The motion-aware transfer (``edgeis.client.transfer``) and the
baselines (``edgeis.client.trackers``) implement it; both, the policy and the pipeline import
this module, which imports none of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np


class TransferMethod(StrEnum):
    """What produced a shown mask; its value is the name traces, reports and overlays print."""

    EDGE = "edge"  # the edge's mask on its own frame
    TRUTH = "truth"  # a ground-truth mask standing in for the edge's (benchmarks)
    HOLD = "hold"  # the source mask unchanged
    VO = "vo"  # the source contour through 3D by the camera's motion (a static object)
    VO_OBJECT = "vo-object"  # the source contour through 3D by the object's own rigid motion
    HOMOGRAPHY = "homography"  # a homography of the object's tracked features
    SHIFT = "shift"  # the median shift of the object's tracked features
    FLOW = "flow"  # dense optical flow
    MOTION_VECTORS = "motion-vectors"  # block motion vectors (the ``eaar`` baseline)
    KCF = "kcf"  # a KCF box (the ``edgeduet`` baseline)
    REFERENCE = "reference"  # chained full-frame DIS, the transfer yardstick
    BOUND = "bound"  # the ground-truth bound of transfer (last edge frame)
    BOUND_ALL = "bound-all"  # the ground-truth bound of transfer (every edge frame)


@dataclass(frozen=True, kw_only=True)
class TrackedMask:
    """One object's mask on the current frame.

    instance_id: the device's id for the object (stable across frames); class_id: model class;
    score: the edge's confidence; mask: (H, W) bool; source_frame: index of the frame whose edge
    result this mask derives from; method: what produced it (a ``TransferMethod`` or its value;
    any other string is refused).
    """

    instance_id: int
    class_id: int
    score: float
    mask: np.ndarray
    source_frame: int
    method: TransferMethod

    def __post_init__(self) -> None:
        if not isinstance(self.method, TransferMethod):
            object.__setattr__(self, "method", TransferMethod(self.method))


def _no_points() -> np.ndarray:
    return np.zeros((0, 2), np.float32)


@dataclass(frozen=True, kw_only=True)
class TrackerSignals:
    """What a tracker can tell about its last predicted frame (``MaskTracker.signals``).

    has_edge_result: an edge result has been applied. new_content_share: share (0..1) of the
    frame's features first seen after the last edge frame. new_content_xy: (N, 2) float32 pixels
    of those features. static_ids: objects carried through 3D as static (world pose unchanged).
    confidence: instance id -> transfer confidence 0..1, for the objects the tracker can judge.
    """

    has_edge_result: bool
    new_content_share: float = 0.0
    new_content_xy: np.ndarray = field(default_factory=_no_points)
    static_ids: frozenset[int] = frozenset()
    confidence: Mapping[int, float] = field(default_factory=dict)


class MaskTracker(Protocol):
    """Carries edge masks forward to the frames in between edge results."""

    name: str

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        """Accept the edge's masks for frame ``frame_index`` (image: (H, W, 3) uint8 BGR)."""
        ...

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        """Masks for frame ``frame_index``, which is at least as new as every update's frame."""
        ...

    def signals(self) -> TrackerSignals | None:
        """What the tracker knows about the frame it last predicted, for the offload policy;
        None for a tracker that sees no features (the policy then judges its objects by the
        masks it shows alone)."""
        ...
