"""Every device mask tracker by name, and the baselines the motion-aware transfer is measured
against.

Modules: ``hold`` (the last edge masks unchanged), ``flow`` (dense DIS optical flow, and the
chained-DIS yardstick), ``eaar`` (block motion vectors), ``edgeduet`` (KCF boxes) with ``kcf``
(the correlation filter), ``replay`` (the frame-to-frame base that replays late edge results).
The ``edgeis`` tracker itself is ``edgeis.client.transfer``. All implement
``edgeis.client.interfaces.MaskTracker``; ``build_tracker`` makes one by name.
"""

from __future__ import annotations

from edgeis.camera import CameraIntrinsics
from edgeis.client.interfaces import MaskTracker
from edgeis.client.trackers.eaar import MotionVectorTracker
from edgeis.client.trackers.edgeduet import KcfBoxTracker
from edgeis.client.trackers.flow import FlowTracker
from edgeis.client.trackers.hold import HoldLastMask
from edgeis.client.transfer.tracker import VoMaskTracker
from edgeis.client.vo.odometry import TrackingParams

TRACKERS = ("hold", "flow", "eaar", "edgeduet", "edgeis", "edgeis-2d")


def build_tracker(
    name: str, *, intrinsics: CameraIntrinsics, vo: TrackingParams | None = None
) -> MaskTracker:
    """The tracker called ``name`` (one of TRACKERS) for a camera with ``intrinsics``; ``vo``:
    the visual odometry's knobs of the edgeis trackers (None: the defaults)."""
    if name == "hold":
        return HoldLastMask()
    if name == "flow":
        return FlowTracker()
    if name == "eaar":
        return MotionVectorTracker()
    if name == "edgeduet":
        return KcfBoxTracker()
    if name == "edgeis":
        return VoMaskTracker(intrinsics, vo)
    if name == "edgeis-2d":
        return VoMaskTracker(intrinsics, vo, transfer_3d=False)
    raise ValueError(f"unknown tracker {name!r}; known: {TRACKERS}")
