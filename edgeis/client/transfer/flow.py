"""``flow``: a deforming object carried by dense DIS flow computed around it only.

For an object neither the 3D transfer nor a close homography carries (a deforming object, too
few features, the camera not localised), the mask shown on the previous frame is carried by
dense flow in a box around it (``edgeis.client.flow_warp.RoiFlowWarp``: per-pixel motion
follows deformation; its cost grows with the object, not the image), its pixels near the
contour then decided by the object's colours in the edge result against those of the
background around it, its edge then snapped to the image's (``appearance``). Across a gap of
frames (a late edge result, skipped frames) the shown mask is first aligned by the tracks the
two frames share.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgeis.client.flow_warp import RoiFlowWarp
from edgeis.client.interfaces import TransferMethod
from edgeis.client.transfer.appearance import edge_aware
from edgeis.client.transfer.homography import MIN_HOMOGRAPHY_MATCHES
from edgeis.client.transfer.labels import pixel_indices
from edgeis.client.transfer.strategy import Carried, ObjectSupport, ObjectView
from edgeis.client.vo.frame import VoFrame
from edgeis.client.vo.odometry import VisualOdometry

FLOW_REACH_FRAMES = 4.0  # the flow box spans this many frames of the object's motion ...
FLOW_MIN_MARGIN_PX = 32  # ... beyond this margin
GAP_ALIGN_PX = 3.0  # RANSAC threshold of the similarity that pre-aligns flow across a gap


def shared_tracks(a: VoFrame, b: VoFrame) -> tuple[np.ndarray, np.ndarray]:
    """Indices (into ``a``'s features, into ``b``'s) of the features both frames share (same
    track)."""
    _, a_i, b_i = np.intersect1d(a.uids, b.uids, return_indices=True)
    return a_i, b_i


@dataclass(frozen=True)
class FlowPlan:
    """Where flow starts: the VO frame ``previous`` the object was last shown on, the (H, W)
    bool or float32 soft mask it was shown with, and the flow box's margin (px; None: the
    warp's own)."""

    previous: VoFrame
    soft: np.ndarray
    margin: int | None


class FlowTransfer:
    """The non-rigid strategy: ``warp`` (one per tracker) around each object, over ``vo``'s
    stored frames. ``forward_backward``: the colour refinement trusts the flow less where its
    forward-backward check fails (a second flow call per object). ``edge_aware``: the mask is
    last filtered by the frame's intensities (``appearance.edge_aware``)."""

    def __init__(
        self, vo: VisualOdometry, warp: RoiFlowWarp, *, forward_backward: bool,
        edge_aware: bool = True,
    ) -> None:  # fmt: skip
        self.vo = vo
        self.warp = warp
        self.forward_backward = forward_backward
        self.edge_aware = edge_aware

    def new_frame(self) -> None:
        """Start a new frame's budget of half-resolution flow."""
        self.warp.new_frame()

    def fit(self, view: ObjectView) -> FlowPlan | None:
        """The plan, or None when the object was not shown on a stored frame of this size. The
        flow box reaches as far as the object's tracks move in FLOW_REACH_FRAMES frames."""
        shown, frame = view.shown, view.frame
        previous = self.vo.frames.get(shown.frame) if shown is not None else None
        if shown is None or previous is None or previous.gray.shape != frame.gray.shape:
            return None
        speed = np.linalg.norm(self.vo.map.velocity[frame.rows[view.dst_i]], axis=1)
        reach = FLOW_REACH_FRAMES * float(np.median(speed)) if len(speed) else np.inf
        margin = None if not np.isfinite(reach) else int(FLOW_MIN_MARGIN_PX + reach)
        return FlowPlan(previous=previous, soft=shown.soft, margin=margin)

    def draw(self, view: ObjectView, plan: FlowPlan) -> Carried:
        frame, image, colour = view.frame, view.image, view.colour
        prev_gray, prev_soft = self.align_across_gap(plan.previous, frame, plan.soft, plan.margin)
        if colour is None or image.ndim != 3:
            soft = self.warp.warp(prev_gray, frame.gray, prev_soft, plan.margin)
        elif self.forward_backward:
            soft, error = self.warp.warp_checked(prev_gray, frame.gray, prev_soft, plan.margin)
            soft = colour.refine(image, soft, error)
        else:
            soft = self.warp.warp(prev_gray, frame.gray, prev_soft, plan.margin)
            soft = colour.refine(image, soft)
        if self.edge_aware:
            soft = edge_aware(frame.gray, soft)
        method = TransferMethod.FLOW
        return Carried(
            mask=soft >= 0.5, method=method, soft=soft,
            support=ObjectSupport(points=len(view.src_i), method=method),
        )  # fmt: skip

    def align_across_gap(
        self, previous: VoFrame, frame: VoFrame, soft: np.ndarray, margin: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``previous``'s (H, W) uint8 grey image and the (H, W) soft (float32) or bool mask on it,
        pre-aligned to ``frame`` when frames lie between them (an edge result that arrived late,
        or frames the device skipped; the mask is then float32): dense flow only follows a few
        frames of motion, so the tracks the two frames share inside the mask give a similarity
        first (RANSAC, GAP_ALIGN_PX) and the flow refines what is left. With fewer than
        MIN_HOMOGRAPHY_MATCHES shared tracks inside the mask the mask is flowed through the
        stored frames between instead (``_flow_through_gap``; ``margin``: the flow's, px).
        Unchanged on consecutive frames."""
        if frame.index - previous.index <= 1:
            return previous.gray, soft
        a, b = shared_tracks(previous, frame)
        px = pixel_indices(previous.xy[a], soft.shape)
        inside = soft[px[:, 1], px[:, 0]] >= 0.5
        if inside.sum() < MIN_HOMOGRAPHY_MATCHES:
            return self._flow_through_gap(previous, frame, soft, margin)
        A, _ = cv2.estimateAffinePartial2D(
            previous.xy[a][inside].astype(np.float32), frame.xy[b][inside].astype(np.float32),
            method=cv2.RANSAC, ransacReprojThreshold=GAP_ALIGN_PX,
        )  # fmt: skip
        if A is None:
            return previous.gray, soft
        size = (soft.shape[1], soft.shape[0])
        gray = cv2.warpAffine(previous.gray, A, size, borderMode=cv2.BORDER_REPLICATE)
        moved = cv2.warpAffine(soft.astype(np.float32), A, size, borderMode=cv2.BORDER_REPLICATE)
        return gray, moved

    def _flow_through_gap(
        self, previous: VoFrame, frame: VoFrame, soft: np.ndarray, margin: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``soft`` on ``previous`` carried by flow through the stored frames between it and
        ``frame``: the grey image of the last frame stepped to and the mask on it. An object
        with too few tracks to align it across the gap moves little from one frame to the
        next, where its small flow box still holds it."""
        gray = previous.gray
        between = [f for i, f in self.vo.frames.items() if previous.index < i < frame.index]
        for step in between:
            if step.gray.shape != gray.shape:
                continue
            soft = self.warp.warp(gray, step.gray, soft, margin)
            gray = step.gray
        return gray, soft
