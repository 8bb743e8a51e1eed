"""``edgeduet``: EdgeDuet-style transfer: a KCF tracker per object box moves and scales its mask.

Each edge mask starts a KCF on the mask's bounding box; on every frame the cached edge mask is
translated to the tracked box centre and scaled by the tracked box scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeis.client.interfaces import TrackedMask, TransferMethod
from edgeis.client.trackers.kcf import KcfTracker
from edgeis.client.trackers.replay import ObjectState, ReplayTracker, shift_scale_mask


@dataclass
class _Kcf:
    tracker: KcfTracker
    source_mask: np.ndarray  # (H, W) float32 edge mask
    centre: tuple[float, float]  # its box centre (x, y) pixels


def mask_box(mask: np.ndarray) -> tuple[float, float, float, float]:
    """(cx, cy, w, h) pixels of the bounding box of (H, W) ``mask`` >= 0.5 (must be non-empty)."""
    ys, xs = np.nonzero(mask >= 0.5)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    return ((x0 + x1 - 1) / 2.0, (y0 + y1 - 1) / 2.0, float(x1 - x0), float(y1 - y0))


class KcfBoxTracker(ReplayTracker):
    """One KCF per object; the edge mask follows the box (translation and scale only)."""

    name = "edgeduet"
    method = TransferMethod.KCF

    def _start(self, gray: np.ndarray, source: TrackedMask, mask: np.ndarray) -> ObjectState:
        box = mask_box(mask)
        kcf = KcfTracker()
        kcf.init(gray, box)
        return ObjectState(source=source, mask=mask, extra=_Kcf(kcf, mask, box[:2]))

    def _step(self, obj: ObjectState, prev: np.ndarray, cur: np.ndarray) -> ObjectState:
        state = obj.extra
        assert isinstance(state, _Kcf)
        cx, cy, _, _ = state.tracker.track(cur)
        obj.mask = shift_scale_mask(state.source_mask, state.centre, (cx, cy), state.tracker.scale)
        return obj
