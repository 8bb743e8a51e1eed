"""The ``bound`` of ``edgeis transfer-eval``: how much of each object a transfer could know.

A tracker carries the masks of the last edge result; parts of an object that the edge frame did
not see (outside its image, behind another object) it can only guess. ``SeenBound`` shows, on
each frame, exactly the pixels of each object that the edge frame saw: every pixel of the
object now is taken back to the edge frame by the ground truth (depth, camera pose, the
object's own pose) and kept when the edge frame shows that object there (within one pixel, for
rounding). Its IoU is the share
of the object the edge frame saw, so it bounds every tracker that does not invent unseen
content (the ``edgeis`` tracker extends masks cut by the image border, so it can pass the bound
a little there). It reads the ground truth of the source, so it exists only for sources that
have depth and poses (the synthetic scenes) and is an evaluation tool, never a device tracker.

``SeenAnyBound`` (``bound-all``) remembers every edge frame so far: each object of any result
is shown where any of those frames saw it. It bounds a tracker that keeps all earlier results
(a map of every object's parts ever segmented); what it misses is content no edge frame has
seen yet, so the gap between the two bounds is all that such a memory could add. It holds each
edge frame's poses, labels and masks (not its depth), and its time per frame grows with the
results held (``synthetic:medium``, 100 frames, a result every 10: a median 127-208 ms a frame
against 44-95 ms for ``bound``); ``transfer-eval --frames`` bounds a run.

``TruthLabelled`` puts a bound behind a device (``edgeis eval``'s ``bound`` system, sim mode):
the device hands it the edge's masks under its own instance ids, and it names each after the
ground-truth instance the mask covers most, so the bound of the run's own result timing can be
scored.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from edgeis.client.interfaces import TrackedMask, TrackerSignals, TransferMethod
from edgeis.datasets import FrameSource, GroundTruth

BOUND_NAME = "bound"
BOUND_ALL_NAME = "bound-all"


class SeenBound:
    """``MaskTracker`` interface over ``source``'s ground truth (see the module docstring)."""

    name = BOUND_NAME
    method = TransferMethod.BOUND
    remembers_all = False  # only the last edge frame (SeenAnyBound: every one so far)

    def __init__(self, source: FrameSource) -> None:
        self._source = source
        k = source.intrinsics
        self._K = np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
        # The edge frames: index, truth, and per instance its mask grown by one pixel.
        self._keys: list[tuple[int, GroundTruth, dict[int, np.ndarray]]] = []

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        """Take frame ``frame_index`` as the (newest) edge frame, for the instances of
        ``masks``."""
        self.take(frame_index, self.truth(frame_index), [m.instance_id for m in masks])

    def signals(self) -> TrackerSignals | None:
        """None: the bound sees no features."""
        return None

    def take(self, frame_index: int, truth: GroundTruth, instance_ids: Sequence[int]) -> None:
        """``update`` from the ground truth of frame ``frame_index`` already read (``truth``),
        for the instances ``instance_ids``."""
        # Rounding to the nearest key pixel would drop pixels at the contour: a pixel lands
        # within one pixel of its true place, so each object's key mask is grown by one.
        grown = {i: cv2.dilate(truth.mask(i).view(np.uint8), np.ones((3, 3))) for i in instance_ids}
        key = (frame_index, dataclasses.replace(truth, depth=None), grown)  # depth: not needed
        self._keys = [*self._keys, key] if self.remembers_all else [key]

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        """Each object of the edge results held, restricted to the pixels those edge frames
        saw (objects with none of them are left out, as trackers leave out empty masks)."""
        if not self._keys:
            return []
        now = self.truth(frame_index)
        out = []
        for instance_id in sorted(set().union(*(grown for _, _, grown in self._keys))):
            ys, xs = np.nonzero(now.instance_map == instance_id)
            seen = np.zeros(len(xs), bool)
            for key_index, key, grown in self._keys:
                if instance_id in grown:
                    seen |= self._seen_in_key(now, key, instance_id, grown[instance_id], xs, ys)
                    source_frame, class_id = key_index, int(key.classes[instance_id])
            if not seen.any():  # out of view, or nothing of it seen: shown as no mask
                continue
            mask = np.zeros(now.shape, bool)
            mask[ys[seen], xs[seen]] = True
            out.append(
                TrackedMask(
                    instance_id=instance_id, class_id=class_id, score=1.0, mask=mask,
                    source_frame=source_frame, method=self.method,
                )
            )  # fmt: skip
        return out

    def check_source(self) -> None:
        """ValueError now unless the source has what the bound reads (depth and camera poses,
        checked on its first frame)."""
        self.truth(0)

    def truth(self, frame_index: int) -> GroundTruth:
        """The ground truth of frame ``frame_index``; ValueError unless it has depth and poses."""
        truth = self._source.frame(frame_index).truth
        if truth is None or truth.depth is None or truth.T_cw is None:
            raise ValueError(
                f"{self._source.ref}: the transfer bound needs ground-truth depth and camera "
                "poses, which this source does not have (use a synthetic: scene)"
            )
        return truth

    def _seen_in_key(
        self, now: GroundTruth, key: GroundTruth, instance_id: int, shown: np.ndarray,
        xs: np.ndarray, ys: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """(N,) bool: which of the object's N pixels (xs, ys) now the edge frame saw as it
        (``shown``: its (H, W) uint8 key mask, grown by one pixel)."""
        assert now.depth is not None and now.T_cw is not None and key.T_cw is not None
        z = now.depth[ys, xs].astype(np.float64)
        rays = np.linalg.solve(self._K, np.stack([xs, ys, np.ones_like(xs)]).astype(np.float64))
        points = np.vstack([rays * z, np.ones(len(xs))])  # (4, N) in the current camera
        to_key = key.T_cw @ self._object_motion(now, key, instance_id) @ np.linalg.inv(now.T_cw)
        in_key = (to_key @ points)[:3]
        h, w = key.shape
        front = in_key[2] > 1e-6
        uv = (self._K @ in_key)[:2] / np.where(front, in_key[2], 1.0)
        u, v = np.round(uv).astype(int)
        inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        seen = np.zeros(len(xs), bool)
        seen[inside] = shown[v[inside], u[inside]] > 0
        return seen

    @staticmethod
    def _object_motion(now: GroundTruth, key: GroundTruth, instance_id: int) -> np.ndarray:
        """(4, 4) world-frame motion taking the object from where it is now to where it was
        in the edge frame (identity without object poses: a static scene)."""
        if instance_id in now.object_poses and instance_id in key.object_poses:
            return key.object_poses[instance_id] @ np.linalg.inv(now.object_poses[instance_id])
        return np.eye(4)


class SeenAnyBound(SeenBound):
    """``bound-all``: each object where any edge frame so far saw it (the module docstring)."""

    name = BOUND_ALL_NAME
    method = TransferMethod.BOUND_ALL
    remembers_all = True


class TruthLabelled:
    """A bound fed masks with any instance ids: each mask is taken as the ground-truth instance
    it covers most (in its frame's instance map); masks over background only are dropped, and
    two masks on one instance name it once (the bound shows each instance from the truth, not
    from the mask handed to it)."""

    def __init__(self, bound: SeenBound) -> None:
        bound.check_source()  # a run fails before it starts, not at its first result
        self._bound = bound
        self.name = bound.name

    def update(self, frame_index: int, image: np.ndarray, masks: Sequence[TrackedMask]) -> None:
        truth = self._bound.truth(frame_index)
        named: dict[int, None] = {}  # ordered, each instance once
        for m in masks:
            covered = np.bincount(truth.instance_map[m.mask].ravel())
            covered[:1] = 0  # background names no instance
            if covered.any():
                named[int(covered.argmax())] = None
        self._bound.take(frame_index, truth, list(named))

    def predict(self, frame_index: int, image: np.ndarray) -> list[TrackedMask]:
        return self._bound.predict(frame_index, image)

    def signals(self) -> TrackerSignals | None:
        return self._bound.signals()


BOUNDS: dict[str, type[SeenBound]] = {BOUND_NAME: SeenBound, BOUND_ALL_NAME: SeenAnyBound}
