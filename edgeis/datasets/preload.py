"""A source's first frames read into memory, so that taking a frame costs (almost) nothing.

A phone's camera delivers each frame for free; a synthetic scene costs ~17 ms a frame to render
and a dataset frame a JPEG decode. A live run that renders on the device's thread charges that
to the device and drops camera frames it would not drop. ``PreloadedSource`` reads the frames
before the run's clock starts and keeps them compactly: the BGR image, the instance map as
uint8 when the ids fit (else int32), the instance classes and poses; depth is dropped (the
device never reads it). About 1.2 MB a 640 x 480 frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.datasets.base import Frame, FrameSource, GroundTruth, check_index

MAX_PRELOAD_BYTES = 4 << 30  # a run whose frames need more than this is refused


@dataclass(frozen=True)
class _Stored:
    """One frame as kept: the image, the compact instance map (None: no ground truth) and the
    truth's other fields."""

    index: int
    time_s: float
    image: np.ndarray
    labels: np.ndarray | None
    classes: dict[int, int]
    T_cw: np.ndarray | None
    object_poses: dict[int, np.ndarray]


class PreloadedSource:
    """The first ``frames`` frames of ``source`` (a ``FrameSource``), read at construction."""

    def __init__(self, source: FrameSource, frames: int) -> None:
        if not 1 <= frames <= len(source):
            raise ValueError(f"cannot preload {frames} frames of {source.ref!r} ({len(source)})")
        self.ref = source.ref
        self.intrinsics: CameraIntrinsics = source.intrinsics
        self.fps = source.fps
        self.class_names = source.class_names
        self._frames: list[_Stored] = []
        used = 0
        for index in range(frames):
            stored = _compact(source.frame(index))
            used += stored.image.nbytes + (0 if stored.labels is None else stored.labels.nbytes)
            if used > MAX_PRELOAD_BYTES:
                raise ValueError(
                    f"preloading {frames} frames of {source.ref!r} needs more than "
                    f"{MAX_PRELOAD_BYTES >> 30} GiB; run shorter or without preloading"
                )
            self._frames.append(stored)

    def __len__(self) -> int:
        return len(self._frames)

    def __repr__(self) -> str:
        return f"PreloadedSource({self.ref!r}, frames={len(self._frames)})"

    def frame(self, index: int) -> Frame:
        stored = self._frames[check_index(index, len(self._frames), self.ref)]
        truth = None
        if stored.labels is not None:
            truth = GroundTruth(
                instance_map=stored.labels.astype(np.int32), classes=stored.classes,
                T_cw=None if stored.T_cw is None else stored.T_cw.copy(),
                object_poses={k: v.copy() for k, v in stored.object_poses.items()},
            )  # fmt: skip
        # A copy, as every source hands out (datasets.base): a caller may draw on it. About
        # 0.1 ms for a 640 x 480 frame, against ~17 ms to render one.
        image = stored.image.copy()
        return Frame(index=stored.index, time_s=stored.time_s, image=image, truth=truth)


def _compact(frame: Frame) -> _Stored:
    """``frame`` without depth, its instance map as uint8 where the ids fit."""
    truth = frame.truth
    if truth is None:
        return _Stored(frame.index, frame.time_s, frame.image, None, {}, None, {})
    labels = truth.instance_map
    if labels.size and int(labels.max()) <= np.iinfo(np.uint8).max:
        labels = labels.astype(np.uint8)
    return _Stored(
        frame.index, frame.time_s, frame.image, labels, dict(truth.classes), truth.T_cw,
        dict(truth.object_poses),
    )  # fmt: skip
