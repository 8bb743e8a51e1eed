"""``flow``: dense optical flow (DIS) warps every mask from one frame to the next.

A strong classical reference: per-pixel motion handles deforming objects, but the warp drifts
as errors accumulate frame after frame and it cannot see an object's parts it has not seen.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeis.client.interfaces import TransferMethod
from edgeis.client.trackers.replay import ObjectState, ReplayTracker

DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


class DenseFlowWarp:
    """Backward dense flow: the current frame's pixel x takes the mask value at x + flow(x).

    The flow runs from the current to the previous grey image, so the warp is a gather
    (``cv2.remap``) without holes.
    """

    def __init__(self, preset: str = "fast") -> None:
        if preset not in DIS_PRESETS:
            raise ValueError(f"unknown DIS preset {preset!r}; choose one of {sorted(DIS_PRESETS)}")
        self._dis = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
        self._grid: np.ndarray | None = None
        self.map_x: np.ndarray | None = None
        self.map_y: np.ndarray | None = None

    def compute(self, prev: np.ndarray, cur: np.ndarray) -> None:
        """Flow between two (H, W) uint8 grey images; sets ``map_x``, ``map_y`` (H, W) float32."""
        flow = self._dis.calc(cur, prev, None)
        h, w = cur.shape
        if self._grid is None or self._grid.shape[1:] != (h, w):
            ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
            self._grid = np.stack([xs, ys])
        self.map_x = self._grid[0] + flow[..., 0]
        self.map_y = self._grid[1] + flow[..., 1]

    def warp(self, mask: np.ndarray) -> np.ndarray:
        """(H, W) float32 ``mask`` of the previous frame carried to the current one."""
        assert self.map_x is not None and self.map_y is not None, "compute() first"
        return cv2.remap(mask, self.map_x, self.map_y, cv2.INTER_LINEAR, borderValue=0.0)


class FlowTracker(ReplayTracker):
    """Carries each mask by dense DIS flow between consecutive frames (soft masks, no rounding).

    The default preset, medium, is the dense-flow baseline at its usual strength: the faster
    presets carry masks less well on real video (their coarser patches smear the flow across
    object boundaries)."""

    name = "flow"
    method = TransferMethod.FLOW

    def __init__(self, preset: str = "medium") -> None:
        super().__init__()
        self._flow = DenseFlowWarp(preset)

    def _prepare(self, prev: np.ndarray, cur: np.ndarray) -> None:
        self._flow.compute(prev, cur)

    def _step(self, obj: ObjectState, prev: np.ndarray, cur: np.ndarray) -> ObjectState:
        obj.mask = self._flow.warp(obj.mask)
        return obj


class ChainedDisReference(FlowTracker):
    """The yardstick of mask transfer: each keyframe mask warped by chained full-frame DIS flow,
    preset medium, as a soft mask read at 0.5. Fixed, so that it stays the same bar whatever
    ``flow`` and the other trackers become."""

    name = "reference"
    method = TransferMethod.REFERENCE

    def __init__(self) -> None:
        super().__init__("medium")
