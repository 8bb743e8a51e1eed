"""The last few frames of a source kept, so that two readers of one frame render it once.

In a simulation the device reads each camera frame, and the ground-truth transfer bound reads
the same frame's truth again (a synthetic frame costs ~17 ms to render). ``RecentFrames`` keeps
the ``keep`` frames read last and hands out the kept frame again, its image copied as every
source hands images out (a caller may draw on it).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

from edgeis.datasets.base import Frame, FrameSource


class RecentFrames:
    """``source`` with its ``keep`` most recently read frames kept (a ``FrameSource``)."""

    def __init__(self, source: FrameSource, *, keep: int = 8) -> None:
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}")
        self.source = source
        self.ref = source.ref
        self.intrinsics = source.intrinsics
        self.fps = source.fps
        self.class_names = source.class_names
        self._keep = keep
        self._frames: OrderedDict[int, Frame] = OrderedDict()

    def __len__(self) -> int:
        return len(self.source)

    def __repr__(self) -> str:
        return f"RecentFrames({self.source!r}, keep={self._keep})"

    def frame(self, index: int) -> Frame:
        kept = self._frames.get(index)
        if kept is None:
            kept = self.source.frame(index)
            self._frames[index] = kept
            if len(self._frames) > self._keep:
                self._frames.popitem(last=False)
        else:
            self._frames.move_to_end(index)
        return dataclasses.replace(kept, image=kept.image.copy())
