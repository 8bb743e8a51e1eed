"""What any serving order could add to a field run: a first-order estimate from the run itself.

With the model busy and one request in flight per device, the server's order does not change how
many results it gives out a second or how long requests wait in all (every order serves the same
requests, one model call each); it only moves waiting from one device's requests to another's.
A device whose requests wait ``W`` less shows masks about ``SHOWN_AGE_PER_WAIT`` x ``W`` younger,
and its IoU rises by ``iou_per_age_s`` for each second they are younger (the least-squares slope
of its objects' IoU on the age of the masks shown, over its run). Moving waits onto the device
whose IoU falls slowest with age is then the best any order can do, and it gains at most

    order_gain_bound = (1/N) sum_i (s_i - s_min) x SHOWN_AGE_PER_WAIT x W_i

with ``W_i`` device i's mean queue wait and ``s_i`` its slope: every device's wait taken away
whole and handed, at no cost, to the least sensitive device, however long that device would then
wait. It is linear in the age, so it is an estimate, not a proof; it covers orders that reorder
the queue, not ones that refuse requests. A device whose masks are old for a reason no order
touches (its link out for seconds) shows a flat slope, and the estimate then hands it every other
device's wait: the loosest case.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from edgeis.client.observers import Scoring
from edgeis.client.pipeline import FrameShown, PipelineObserver

SHOWN_AGE_PER_WAIT = 1.5
"""Seconds of mean shown mask age per second of queue wait in a closed loop with one request in
flight: a result that waits ``W`` longer is ``W`` older when it arrives, and the next request
leaves ``W`` later, so each result is shown for ``W`` longer too (half of that on average):
``1 + 1/2``."""


class AgeSensitivity(PipelineObserver):
    """Collects each scored object's IoU with the age of the masks shown on its frame; the
    ``scoring`` observer must be attached before this one."""

    def __init__(self, scoring: Scoring) -> None:
        self.scoring = scoring
        self.ages_s: list[float] = []
        self.ious: list[float] = []

    def frame_shown(self, event: FrameShown) -> None:
        score = self.scoring.last
        if score is None or event.mask_age_ms is None:
            return
        for value in score.ious.values():
            self.ages_s.append(event.mask_age_ms / 1e3)
            self.ious.append(value)

    def iou_per_age_s(self) -> float:
        """How much the IoU falls per second of mask age (the negated least-squares slope);
        NaN with fewer than two distinct ages."""
        if len(set(self.ages_s)) < 2:
            return math.nan
        slope = np.polyfit(np.asarray(self.ages_s), np.asarray(self.ious), 1)[0]
        return float(-slope)


def order_gain_bound(devices: Sequence[Mapping[str, object]]) -> float:
    """The module docstring's bound from device rows carrying ``iou_per_age_s`` and
    ``queue_wait_ms_mean`` (rows missing either are left out; NaN when none has both)."""
    pairs = [
        (float(d["iou_per_age_s"]), float(d["queue_wait_ms_mean"]) / 1e3)  # type: ignore[arg-type]
        for d in devices
        if d.get("iou_per_age_s") is not None and d.get("queue_wait_ms_mean") is not None
    ]
    if not pairs:
        return math.nan
    least = min(slope for slope, _ in pairs)
    total = sum((slope - least) * SHOWN_AGE_PER_WAIT * wait_s for slope, wait_s in pairs)
    return total / len(pairs)
