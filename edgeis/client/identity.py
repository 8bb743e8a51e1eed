"""Stable instance ids on the device: which object of a new edge reply is which shown object.

The edge returns instances without ids. The device matches them to the masks it showed on the
very frame it sent (pixel-aligned, so no motion between them): one-to-one, same class only,
maximising total IoU, and a pair counts only at IoU >= ``min_iou``. A matched instance keeps the
shown object's id; the others get fresh ids. So an object keeps its id across replies, which
per-object history (poses, keyframe rules, priors) relies on.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from edgeis.scoring import Prediction, max_weight_assignment, same_class_ious

MIN_MATCH_IOU = 0.3


class InstanceIdentity:
    """Hands out instance ids: matched to the shown objects, or new (from 1 up, never reused,
    and above every id shown so far)."""

    def __init__(self, *, min_iou: float = MIN_MATCH_IOU) -> None:
        self._fresh = itertools.count(1)
        self._highest = 0
        self._min_iou = min_iou

    def assign(
        self,
        masks: Sequence[np.ndarray],
        classes: Sequence[int],
        shown: Sequence[tuple[int, int, np.ndarray]],
    ) -> list[int]:
        """Ids for reply ``masks`` ((H, W) bool, with ``classes``), given the ``shown`` objects
        as (instance_id, class_id, mask) on the same frame."""
        ids: list[int | None] = [None] * len(masks)
        if masks and shown:
            weights = same_class_ious(
                [Prediction(class_id=c, mask=m) for c, m in zip(classes, masks, strict=True)],
                [Prediction(class_id=c, mask=m) for _, c, m in shown],
            )
            for r, c in max_weight_assignment(weights):
                if weights[r, c] >= self._min_iou:
                    ids[r] = shown[c][0]
        self._highest = max([self._highest, *(instance_id for instance_id, _, _ in shown)])
        return [i if i is not None else self._next() for i in ids]

    def _next(self) -> int:
        while (candidate := next(self._fresh)) <= self._highest:
            pass
        self._highest = candidate
        return candidate
