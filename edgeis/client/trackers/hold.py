"""``hold``: the last edge masks shown unchanged, the floor every real tracker must beat."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from edgeis.client.interfaces import TrackedMask, TrackerSignals, TransferMethod


class HoldLastMask:
    """Shows the last edge masks unchanged ("hold the last mask").

    It ignores all motion, so its accuracy falls as the camera and objects move.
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
                method=TransferMethod.HOLD,
            )
            for m in self._masks
        ]

    def signals(self) -> TrackerSignals | None:
        """None: holding sees no features."""
        return None
